"""Code generated from paperkit.symbolic; see `make generate`."""
