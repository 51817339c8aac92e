"""Nearest-neighbour retrieval of templates in descriptor space."""
