"""The bundled model files (``datasets/*/model.yaml``) and which of them have kinematic loops."""

from __future__ import annotations

from pathlib import Path

from ident.models.model_file import load_model

DATASETS = Path(__file__).resolve().parents[1] / "datasets"


def closed_chain_models() -> list[str]:
    """Folders of ``datasets/`` whose model file has loop closures (parallel robots)."""
    return sorted(f.parent.name for f in DATASETS.glob("*/model.yaml") if load_model(f).loops)


#: A three-link URDF whose second joint mimics the first (multiplier −1.5, offset 0.2): a coupled
#: joint as URDF writes it, for the export tests (URDF and MJCF).
MIMIC = """<robot name="coupled">
  <link name="base"/>
  <joint name="a" type="revolute"><parent link="base"/><child link="la"/><axis xyz="0 1 0"/><origin xyz="0 0 0.2"/>
    <limit lower="-2" upper="2" effort="10" velocity="2"/></joint>
  <link name="la"><inertial><origin xyz="0.1 0 0"/><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="b" type="revolute"><parent link="la"/><child link="lb"/><axis xyz="0 1 0"/><origin xyz="0.3 0 0"/>
    <mimic joint="a" multiplier="-1.5" offset="0.2"/><limit lower="-3" upper="3" effort="10" velocity="2"/></joint>
  <link name="lb"><inertial><origin xyz="0.15 0 0"/><mass value="0.5"/><inertia ixx="0.005" iyy="0.005" izz="0.005" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="c" type="revolute"><parent link="lb"/><child link="lc"/><axis xyz="0 0 1"/><origin xyz="0.3 0 0"/>
    <limit lower="-3" upper="3" effort="10" velocity="2"/></joint>
  <link name="lc"><inertial><origin xyz="0.05 0.02 0"/><mass value="0.3"/><inertia ixx="0.002" iyy="0.002" izz="0.002" ixy="0" ixz="0" iyz="0"/></inertial></link>
</robot>
"""
