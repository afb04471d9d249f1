"""Thin training and evaluation loops over the library's modules."""
