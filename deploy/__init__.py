"""What a user touches: the CLI, scenario files, the process supervisor, recorder, plots and benchmarks. May import every other package."""
