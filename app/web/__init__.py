"""The ``ctrack serve`` web tool's parts: the extension point (:mod:`app.web.context`; the server's and
sessions' state in :mod:`app.web.appcontext`, a tab in :mod:`app.web.view`), rendering and
pixel mapping, the frame cache, tracker propagation and the depth review, and the part-1 panels.
Annotation edits go straight to :class:`sessions.annotator.Annotator` (``ctx.gt``); keyframe
interpolation is :mod:`sessions.keyframes`. :mod:`app.server` wires them into a viser server."""
