"""covis.runtime: one process per robot over DDS, another message source and sink of the
mission (being built; nothing is exported yet)."""
