"""covis.runtime."""
