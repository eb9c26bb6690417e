"""covis.io."""
