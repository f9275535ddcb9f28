"""The operator panel: the station's cycles run from a browser (docs/panel.md).

Layers, top to bottom: ``cli`` (the command, the server and its signals),
``app`` (HTTP routes, the event stream, access and CSRF checks), ``control``
(the panel's state machine around one Station), ``shift`` (counters and
history from the results store), ``events`` (fan-out to every viewer),
``static/`` (the page: plain HTML, CSS and JavaScript, no build step).
"""
