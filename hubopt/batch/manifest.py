"""A batch manifest: the models to plan, the config every plan starts from, and the study (keys with lists of
values, expanded into the grid of all combinations or zipped) (:func:`read_manifest`).

.. code-block:: toml

    [batch]
    study = "grid"                  # or "zip": the i-th values of every key together
    config = "base.toml"            # optional: a config file every plan starts from (relative to the manifest)
    force_control = false           # the programs' force control, as hubopt plan --force-control

    [[models]]
    path = "wheels/a.stl"           # relative to the manifest; no path: the shipped default hub
    name = "a"                      # optional: the file's stem
    scale = 1.0                     # optional: factor to mm
    axis = "auto"                   # optional: as hubopt plan --axis

    [config.plan]                   # optional: overrides of the config, table by table, for every plan
    tighten_rounds = 1

    [study]                         # optional: "table.key" = [values]; one plan per combination and model
    "process.force_n" = [8, 12, 16]

Every plan is one :class:`PlanJob`: a model, a config (as a plain mapping of tables), its name
(``<model>`` or ``<model>__<key>=<value>__...``) and a key over everything its result depends on (the model
file's content, the config, the scale, the axis, the force control and hubopt's version), by which a re-run
skips a plan already done.
"""
from __future__ import annotations

import copy
import hashlib
import itertools
import json
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..errors import InputError
from ..params import read_toml
from ..pipeline.config import _TABLES, Config

BATCH_KEYS = ("study", "config", "force_control")
MODEL_KEYS = ("path", "name", "scale", "axis")


@dataclass(frozen=True)
class PlanJob:
    """One plan of a batch: name (its folder's), model path (None: the shipped default hub), scale, axis, the
    config as a mapping of tables, the study's values of this plan ({"table.key": value}), force_control and
    the key of its inputs (hex)."""

    name: str
    model: str | None
    scale: float
    axis: str
    config: dict
    study: dict
    force_control: bool
    key: str

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "model": self.model, "scale": self.scale, "axis": self.axis,
                "config": self.config, "study": self.study, "force_control": self.force_control, "key": self.key}


def _file_digest(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _safe(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.=+-]+", "-", text).strip("-") or "plan"


def _merge(base: dict, over: dict, where: str) -> dict:
    out = copy.deepcopy(base)
    for table, keys in over.items():
        if table not in _TABLES:
            raise InputError(f"{where}: unknown table [{table}]; valid tables are {sorted(_TABLES)}")
        if not isinstance(keys, dict):
            raise InputError(f"{where}: [{table}] must be a table of keys, not {keys!r}")
        out.setdefault(table, {}).update(keys)
    return out


def _study(table: Any, mode: str, where: str) -> list[dict]:
    """The study's combinations: [{"table.key": value}], one per plan (one empty one without a study)."""
    if not table:
        return [{}]
    if not isinstance(table, dict):
        raise InputError(f"{where}: [study] must be a table of \"table.key\" = [values]")
    keys, values = [], []
    for name, vals in table.items():
        if name.count(".") != 1 or name.split(".")[0] not in _TABLES:
            raise InputError(f"{where}: [study] key {name!r} must be \"table.key\" with a table of "
                             f"{sorted(_TABLES)}")
        if not isinstance(vals, list) or not vals:
            raise InputError(f"{where}: [study] {name} = {vals!r}: expected a non-empty list of values")
        keys.append(name)
        values.append(vals)
    if mode == "zip":
        lengths = {len(v) for v in values}
        if len(lengths) != 1:
            raise InputError(f"{where}: [batch] study = \"zip\" needs lists of one length; the [study] lists have "
                             f"{', '.join(f'{k}: {len(v)}' for k, v in zip(keys, values))}")
        combos = list(zip(*values))
    else:
        combos = list(itertools.product(*values))
    return [dict(zip(keys, c)) for c in combos]


def read_manifest(path: str | Path) -> list[PlanJob]:
    """The plans of a manifest file (see the module), each config checked as a config file is; InputError
    naming the manifest, the table and the value otherwise."""
    from .. import __version__
    path = Path(path)
    data = read_toml(path, "manifest")
    where = str(path)
    unknown = sorted(set(data) - {"batch", "models", "config", "study"})
    if unknown:
        raise InputError(f"{where}: unknown table(s) {unknown}; a manifest has [batch], [[models]], [config] and "
                         "[study]")
    batch = data.get("batch", {})
    if not isinstance(batch, dict) or set(batch) - set(BATCH_KEYS):
        raise InputError(f"{where}: [batch] takes the keys {list(BATCH_KEYS)}")
    mode = batch.get("study", "grid")
    if mode not in ("grid", "zip"):
        raise InputError(f"{where}: [batch] study = {mode!r}: expected \"grid\" or \"zip\"")
    force_control = batch.get("force_control", False)
    if not isinstance(force_control, bool):
        raise InputError(f"{where}: [batch] force_control = {force_control!r}: expected true or false")
    base: dict = {}
    if "config" in batch:
        cfg_path = path.parent / str(batch["config"])
        base = Config.from_toml(cfg_path).to_dict()
    base = _merge(base, data.get("config", {}), f"{where} [config]")
    models = data.get("models")
    if not isinstance(models, list) or not models:
        raise InputError(f"{where}: no [[models]]: list at least one (a [[models]] table without path is the "
                         "shipped default hub)")
    jobs: list[PlanJob] = []
    combos = _study(data.get("study"), mode, where)
    for i, m in enumerate(models):
        if not isinstance(m, dict) or set(m) - set(MODEL_KEYS):
            raise InputError(f"{where}: [[models]] #{i + 1} takes the keys {list(MODEL_KEYS)}")
        model = None
        if "path" in m:
            model = (path.parent / str(m["path"])).resolve()
            if not model.is_file():
                raise InputError(f"{where}: [[models]] #{i + 1} path = {m['path']!r}: no such file ({model})")
        scale = m.get("scale", 1.0)
        if isinstance(scale, bool) or not isinstance(scale, (int, float)) or not scale > 0:
            raise InputError(f"{where}: [[models]] #{i + 1} scale = {scale!r}: expected a number > 0")
        axis = str(m.get("axis", "auto"))
        stem = _safe(str(m.get("name", model.stem if model else "hub5")))
        digest = _file_digest(model) if model else "default-hub"
        for combo in combos:
            over: dict = {}
            for name, value in combo.items():
                table, key = name.split(".")
                over.setdefault(table, {})[key] = value
            cfg = _merge(base, over, f"{where} [study]")
            try:
                Config.from_dict(cfg)
            except InputError as exc:
                raise InputError(f"{where}: the plan of {stem} with {combo or 'no study values'}: {exc}") from None
            label = "__".join(f"{k.split('.')[1]}={v}" for k, v in combo.items())
            name = _safe(stem + (f"__{label}" if label else ""))
            key = hashlib.sha256(json.dumps({"model": digest, "config": cfg, "scale": float(scale), "axis": axis,
                                             "force_control": force_control, "version": __version__},
                                            sort_keys=True, default=str).encode()).hexdigest()
            jobs.append(PlanJob(name, str(model) if model else None, float(scale), axis, cfg, combo, force_control,
                                key))
    names = [j.name for j in jobs]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise InputError(f"{where}: two plans would be named {twice[0]!r}: give the models distinct names")
    return jobs
