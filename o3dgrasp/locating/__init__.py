"""Locating parts in a bin's scan from their CAD."""
