"""Training: the loop (`trainer`), environment collection (`collect`) and per-epoch diagnostics."""
