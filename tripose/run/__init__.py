"""Run handling shared by the entry points: config checks, command-line overrides, run folders,
resume, building the datamodule / module / trainer from a config, and process settings."""
