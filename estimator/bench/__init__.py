"""Benchmarks and stability sweeps of the estimators: speed against accuracy and latency on the
standard scenes (`rig bench`), failure boundaries under swept conditions (`scripts/stability_maps`),
and accuracy on the real flight record (`scripts/real_flight_table`)."""
