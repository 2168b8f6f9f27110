"""Retention: dropping the raw reads of old passes while keeping passes, estimates and reports."""
