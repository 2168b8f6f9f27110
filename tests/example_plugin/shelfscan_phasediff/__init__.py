"""The tutorial's example localizer (docs/writing-a-plugin.md)."""
