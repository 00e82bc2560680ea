"""The tools behind `scripts/`: benchmarks that measure a ratio against a baseline in the same run,
and reports that regenerate documents from a run. One module per script (`scripts/<name>` runs
`python -m tools.<name>`); the shell scripts only bootstrap the venv and call them.

The top layer: a tool may import every project package, and none imports a tool."""
