"""The preference store: SQL models, migrations, frame files and dataset building.

Nothing here knows about HTTP. Engines are built from a URL by ``storage.db.make_engine``;
nothing connects at import time.
"""
