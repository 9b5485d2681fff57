"""A run's dataset inputs (the MLflow UI's Dataset column): the record a data split becomes (`dataset_input`), and
how a store words the duplicate key it answers when two runs insert the same dataset at once (`DUPLICATE_KEY_MARKERS`,
which the outbox sends again: `pico_dist.tracking.outbox.is_duplicate_key`)."""

from __future__ import annotations

import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import Any

#: The fields of an `mlflow.entities.Dataset`, as the outbox sends them.
DATASET_FIELDS = ("name", "digest", "source_type", "source", "schema", "profile")

# How the SQL stores behind a tracking server word a duplicate key: sqlite, PostgreSQL, MySQL.
DUPLICATE_KEY_MARKERS = ("UNIQUE constraint failed", "duplicate key value", "Duplicate entry")


def dataset_input(
    name: str, digest: str, source: str | Path, context: str, tags: Mapping[str, Any] | None = None
) -> tuple[dict[str, Any], dict[str, str]]:
    """(the `DATASET_FIELDS` of the dataset, its input tags) that ``mlflow.log_input`` would send for ``name``
    (``LND/TRAIN``), ``digest`` (e.g. `pico_dist.data.digest.split_digest`), ``source`` (a local path), ``context``
    (``training`` / ``evaluation``, the tag ``mlflow.data.context``) and extra input ``tags``."""
    from mlflow.data.dataset_source_registry import resolve_dataset_source
    from mlflow.data.meta_dataset import MetaDataset
    from mlflow.utils.mlflow_tags import MLFLOW_DATASET_CONTEXT

    with warnings.catch_warnings():  # a local path matches two equivalent registered sources
        warnings.simplefilter("ignore", UserWarning)
        src = resolve_dataset_source(str(Path(source).resolve()))
    # MLflow's Dataset marks `profile` abstract but is no ABC, and MetaDataset (which does not define it) is what
    # mlflow.log_input builds: mypy takes the marker for an abstract class.
    meta = MetaDataset(src, name=name, digest=digest)  # type: ignore[abstract]
    entity = meta._to_mlflow_entity()  # what mlflow.log_input sends
    input_tags = {**{k: str(v) for k, v in (tags or {}).items()}, MLFLOW_DATASET_CONTEXT: context}
    return {f: getattr(entity, f) for f in DATASET_FIELDS}, input_tags
