"""The run folder: its file names and schemas (`results`), atomic checksummed files (`runfiles`),
the folder and its logs (`runlog`) and checkpoints (`checkpoint`)."""
