"""Output: previews, export and the session report."""
