"""The operator panel: the station's cycles run from a browser (docs/panel.md).

Layers, top to bottom: ``build`` (an opened station served: the state machine, access rules and app;
``compass-eol panel`` in cli/panel.py and the test harness both use it), ``server`` (uvicorn and the
signals), ``app`` (HTTP routes, the event stream, access and CSRF checks), ``control`` (the panel's state
machine around the unit lifecycle of stations/production.py), ``shift`` (counters and history from the
results store), ``events`` (fan-out to every viewer), ``static/`` (the page: plain HTML, CSS and
JavaScript, no build step).
"""
