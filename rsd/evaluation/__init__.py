"""Evaluation of a trained agent: CoverCoords (`cover`), zero-shot goal reaching (`zeroshot`) and
evaluating a checkpoint into eval.parquet (`run`)."""
