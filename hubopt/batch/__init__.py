"""Many plans on Dask's distributed scheduler: a manifest of models and a study of config values
(:mod:`hubopt.batch.manifest`), run one task per plan (:func:`hubopt.batch.run.run`)."""
