"""The one port: FastAPI app, edge defences, the page, the viser host and its websocket proxy."""
