"""The memory format: a previous scan's frames on disk (``index``: layout and paths, ``writer``, ``reader``)."""
