"""Persistence: the crash-safe run store."""

from autorobotist.store.run import SCHEMA_VERSION, EvalRecord, RunStore, StoreError

__all__ = ["SCHEMA_VERSION", "EvalRecord", "RunStore", "StoreError"]
