"""The web console's pages: what each page shows, assembled from the domains' service functions,
and the drawings (inline SVG, made on the server). The routes, the sign-in and the templates'
rendering are the API's (``shelfscan.api.routers.console``)."""

from pathlib import Path

TEMPLATES_DIR = Path(__file__).parent / "templates"
STATIC_DIR = Path(__file__).parent / "static"
