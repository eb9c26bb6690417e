"""covis.sim."""
