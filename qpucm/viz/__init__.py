"""Seeing a run: matplotlib plots, a meshcat scene and an offline HTML replay."""
