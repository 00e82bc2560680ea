"""Types shared by every layer: the sample batch, the error classes, physical constants."""
