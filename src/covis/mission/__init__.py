"""covis.mission."""
