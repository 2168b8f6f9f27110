"""A fake Impinj reader speaking LLRP over TCP, for the collector tests (see server.py)."""
