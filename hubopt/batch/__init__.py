"""Many plans on Dask's distributed scheduler: a manifest of models and a study of config values
(:mod:`hubopt.batch.manifest`), one task per plan (:func:`run`, :mod:`hubopt.batch.engine`)."""
from .engine import BatchResult, run

__all__ = ["BatchResult", "run"]
