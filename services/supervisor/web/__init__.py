"""The supervisor's web part: the FastAPI app and its server (app.py), the operator's
authentication (auth.py), the status view (view.py), Prometheus metrics (metrics.py) and the
operator's page (static/). Only this package imports fastapi, starlette and uvicorn."""
