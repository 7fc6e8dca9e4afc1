"""Applications on top of the library: the command line, benchmarks, the farm, figures and the demo."""
