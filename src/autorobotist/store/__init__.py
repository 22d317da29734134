"""Persistence: the crash-safe run store and its one-writer lock."""

from autorobotist.store.lock import RunLock, RunLocked, lock_holder
from autorobotist.store.run import SCHEMA_VERSION, EvalRecord, RunStore, StoreError

__all__ = ["SCHEMA_VERSION", "EvalRecord", "RunLock", "RunLocked", "RunStore", "StoreError", "lock_holder"]
