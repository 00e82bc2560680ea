"""Benchmarks and stability sweeps of the estimators: speed against accuracy and latency on the
standard scenes (`rig bench`), failure boundaries under swept conditions (`scripts/stability_maps`),
and accuracy on the real flight record (`rig bench --real-flight`).

An application above `estimator/` and `mock_hw/` (it simulates scenes and runs the estimators on
them); the estimator library itself knows nothing of it."""
