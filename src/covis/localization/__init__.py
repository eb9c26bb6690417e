"""covis.localization."""
