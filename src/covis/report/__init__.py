"""covis.report."""
