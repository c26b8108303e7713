"""service/: the job service over frozen MCP primitive sets (``primo serve``).

``app`` the FastAPI app and its routes, ``models`` the request and response bodies, ``store``
the SQLite job store, ``workers`` the training worker pool, ``sse`` the event stream,
``primitive_sets`` the bundled and uploaded sets, ``guard`` the API key and body limits,
``errors`` the error body and the one handler of unexpected exceptions, ``lock`` one server per
data dir, ``views`` rows as models and the downloadable files, ``config`` the settings,
``client`` a Python client (httpx) that ``primo jobs`` uses.
"""
