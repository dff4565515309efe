"""SPAR server: the FastAPI app, auth, REST routes, WebSocket hub, viser map and the CLI."""
