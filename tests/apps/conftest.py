"""The web app's fixtures: the server (one per test file) and its clients."""

from tests.apps.helpers import app_server, client_for  # noqa: F401  (fixtures)
