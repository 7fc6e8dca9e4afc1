"""Scenes: the file format (schema), loading and validation, meshes and primitives, and the timeline that runs them."""
