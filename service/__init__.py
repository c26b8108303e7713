"""service/: the FastAPI job service over frozen primitive sets (issue 6; not implemented yet)."""
