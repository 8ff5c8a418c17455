"""Figures (matplotlib, PNG), apart from the algorithms.  Each module draws one kind of figure.

matplotlib is imported inside the functions with the non-interactive Agg backend.
"""
