"""The bundled model files (``datasets/*/model.yaml``) and which of them have kinematic loops."""

from __future__ import annotations

from pathlib import Path

from ident.models.model_file import load_model

DATASETS = Path(__file__).resolve().parents[1] / "datasets"


def closed_chain_models() -> list[str]:
    """Folders of ``datasets/`` whose model file has loop closures (parallel robots)."""
    return sorted(f.parent.name for f in DATASETS.glob("*/model.yaml") if load_model(f).loops)
