"""Routers for the resources whose domains have no views module of their own here."""
