"""covis.reconstruction."""
