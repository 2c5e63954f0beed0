"""The pipeline: the configuration, one sub-region's plan, the whole plan (:func:`plan_hub`) and its summary."""
