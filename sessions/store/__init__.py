"""The session store: sessions, ground truth with undoable history, parameter sets and tracker runs.

SQLite (WAL) in one file ``<home>/ctrack.db``. :mod:`sessions.store.api` is the facade and says which
module holds which aggregate (sessions, annotations and history, parameter sets, runs);
:mod:`sessions.store.schema` has the layout and migrations. Typical use::

    from sessions.store import Store, default_home
    with Store(default_home()) as store:
        store.create_session("coke", "/data/otb/Coke", import_gt=True)
        edit = store.set_box("coke", 12, (10, 20, 30, 40), author="alice")
        store.undo("coke", author="alice")
"""

from sessions.store.api import (
    DB_NAME,
    Store,
    default_home,
    owner_is_gone,
    record_to_json,
    software_version,
    validate_name,
)
from sessions.store.schema import SCHEMA_VERSION
from sessions.store.types import (
    Annotation,
    Edit,
    EditKind,
    Fingerprint,
    FingerprintReport,
    FrameChange,
    Label,
    Origin,
    ParamSet,
    RunFrame,
    RunInfo,
    RunStatus,
    SequenceKind,
    SequenceStatus,
    SessionInfo,
    SessionSummary,
    UndoState,
    gt_of,
)

__all__ = [
    "DB_NAME",
    "SCHEMA_VERSION",
    "Annotation",
    "Edit",
    "EditKind",
    "Fingerprint",
    "FingerprintReport",
    "FrameChange",
    "Label",
    "Origin",
    "ParamSet",
    "RunFrame",
    "RunInfo",
    "RunStatus",
    "SequenceKind",
    "SequenceStatus",
    "SessionInfo",
    "SessionSummary",
    "Store",
    "UndoState",
    "default_home",
    "gt_of",
    "owner_is_gone",
    "record_to_json",
    "software_version",
    "validate_name",
]
