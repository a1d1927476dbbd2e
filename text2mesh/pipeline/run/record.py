"""``config.json``: the record of a run, typed.

A run folder's record holds every resolved setting (the layout of :class:`StylizeConfig`, with the
anchor and render size the run settled), what the run resolved (device, precision, encoder, the
source mesh's frame), and, once it is finished, its final score and the textured copy. The
checkpoint carries the same record, so ``--resume`` reads it back from either.

Schema versions: 2 adds the ``schema`` key to the layout that version 1 files (written before
the key existed) already have, so both are read alike; a record of a later schema is refused in
one line. Readers get the defaults the oldest records imply: no ``up`` means +y, no precision fp32.
"""

from __future__ import annotations

import dataclasses
import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from text2mesh.config_dicts import config_from_dict as rebuild
from text2mesh.errors import ConfigError
from text2mesh.io.mesh import UP_AXES, Normalization, check_up
from text2mesh.pipeline.run.logs import write_json
from text2mesh.pipeline.settings.stylize import StylizeConfig, config_from_dict

__all__ = ["RECORD_SCHEMA", "EXPORT_UNFITTED", "MeshFrame", "Resolved", "RunRecord"]

RECORD_SCHEMA = 2
"""The layout version this text2mesh writes, and the newest it reads."""

EXPORT_UNFITTED = {"center": [0.0, 0.0, 0.0], "scale": 1.0}
"""The ``export_fit`` of runs that export ``v + n d`` in the input's frame, as the reference does
(earlier versions re-fitted the displaced mesh into the input's bounding sphere and recorded that fit)."""

_OUTCOME_KEYS = ("final_score", "texture", "skipped_outputs", "outputs_made")


@dataclass
class MeshFrame:
    """The source mesh as the run stylized it.

    Attributes:
        vertices, faces: its counts after repair and refinement.
        center, scale: the normalization from the file's frame into the stylize frame.
        fingerprint: hash of the mesh as stylized (None in records that predate it).
    """

    vertices: int
    faces: int
    center: list[float]
    scale: float
    fingerprint: str | None = None


@dataclass
class Resolved:
    """What a run settled beyond its settings.

    Attributes:
        device, precision: where and at which arithmetic the encoder ran.
        anchor_source: where the anchor came from ("searched", "given", "preset ...", ...).
        encoder: the encoder's description and weights identity.
        targets: one name per target row (the text, image and mesh targets).
        mesh: the source mesh's frame (None in records that lack it).
        export_fit: the similarity ``(v - center) / scale`` that fitted the exported, displaced mesh
            into the stylize frame: :data:`EXPORT_UNFITTED` today (None for colour-only runs).
        regions: each ``--region``'s name, prompt, face count and digest, anchor and framing
            sphere (None: none).
        inputs: ``{absolute path: sha256}`` of the region index files and the image the run read
            (:mod:`~text2mesh.pipeline.run.inputs`; None: none, or a record that predates them).
        lights: the fixed light rig a material run's final score, render.png, turntable and
            ``evaluate`` are shaded under (``LightRig.to_json``; None: a diffuse run).
    """

    device: str = "cpu"
    precision: str = "fp32"
    anchor_source: str = "given"
    encoder: dict = field(default_factory=dict)
    targets: list[str] = field(default_factory=list)
    mesh: MeshFrame | None = None
    export_fit: dict | None = None
    regions: list[dict] | None = None
    inputs: dict | None = None
    lights: dict | None = None

    @classmethod
    def from_json(cls, data) -> Resolved:
        data = data if isinstance(data, dict) else {}
        known = {f.name for f in dataclasses.fields(cls)} - {"mesh"}
        mesh = data.get("mesh")
        try:
            frame = rebuild(MeshFrame, mesh) if isinstance(mesh, dict) else None
        except ConfigError:  # a frame this version cannot read is one the record lacks
            frame = None
        return cls(**{k: v for k, v in data.items() if k in known}, mesh=frame)

    def to_json(self) -> dict:
        data = dataclasses.asdict(self)
        return {k: v for k, v in data.items() if v is not None}


@dataclass
class RunRecord:
    """A run's ``config.json``.

    Attributes:
        config: the resolved settings (``views.anchor`` and ``views.render_size`` as the run settled them).
        resolved: what the run resolved (:class:`Resolved`).
        final_score: the finished run's score (``FinalScore.to_json``); None while unfinished.
        texture: the textured copy's record, when one was made.
        skipped_outputs: ``{output: why}`` of the optional outputs that failed.
        outputs_made: the outputs made for the run's trained state (``render.png``, ``turntable.gif``,
            the textured copy, ``loss.png``), kept when their making was interrupted, so that
            ``--resume`` makes only the others (None: none yet, or a record that predates the list).
        schema: the layout version the record was read with.
    """

    config: StylizeConfig
    resolved: Resolved = field(default_factory=Resolved)
    final_score: dict | None = None
    texture: dict | None = None
    skipped_outputs: dict | None = None
    outputs_made: list | None = None
    schema: int = RECORD_SCHEMA

    @property
    def finished(self) -> bool:
        """Every iteration and the outputs are done (the final score is written last)."""
        return self.final_score is not None

    @property
    def up(self) -> str:
        """The up axis the run's file was read with (+y for records that predate the setting)."""
        return self.config.up if isinstance(self.config.up, str) and self.config.up in UP_AXES else "+y"

    @property
    def anchor(self) -> tuple[float, float] | None:
        anchor = self.config.views.anchor
        if anchor is None or len(anchor) != 2 or not all(isinstance(a, (int, float)) for a in anchor):
            return None
        return float(anchor[0]), float(anchor[1])

    @property
    def background(self) -> tuple[float, float, float]:
        return tuple(float(c) for c in self.config.views.background)

    def source_normalization(self, where, up: str | None = None) -> Normalization:
        """The run's stylize frame; ``up`` names the up axis of the files mapped into it (default: the run's).

        Raises:
            ConfigError: the record does not hold the source mesh's frame (``where`` names the run).
        """
        if self.resolved.mesh is None:
            raise ConfigError(f"{where}: its settings do not record the source mesh's frame; re-run the stylization")
        return Normalization(center=np.asarray(self.resolved.mesh.center, dtype=np.float64),
                             scale=float(self.resolved.mesh.scale), up=check_up(up or self.up))

    def to_json(self) -> dict:
        data = dataclasses.asdict(self.config)
        data["resolved"] = self.resolved.to_json()
        for key in _OUTCOME_KEYS:
            if getattr(self, key) is not None:
                data[key] = getattr(self, key)
        data["schema"] = RECORD_SCHEMA
        return data

    @classmethod
    def from_json(cls, data: dict, where) -> RunRecord:
        """Read a record (a ``config.json`` object, or a checkpoint's copy of it).

        Raises:
            ConfigError: a record of a later schema, or settings this version cannot rebuild.
        """
        schema = data.get("schema", 1)
        if not isinstance(schema, int) or not 1 <= schema <= RECORD_SCHEMA:
            raise ConfigError(f"{where} was written by another version of text2mesh (record schema {schema!r}; this "
                              f"version reads 1 to {RECORD_SCHEMA}); use that version, or stylize it again")
        settings = {k: v for k, v in data.items() if k not in ("resolved", "schema", *_OUTCOME_KEYS)}
        config = config_from_dict(settings, str(where))
        if config.up is None:  # a run from before the up axis was recorded stylized the file's +y up
            config = dataclasses.replace(config, up="+y")
        clip = settings.get("clip")
        if not (isinstance(clip, dict) and "precision" in clip):  # runs from before --precision ran in fp32
            config = dataclasses.replace(config, clip=dataclasses.replace(config.clip, precision="fp32"))
        return cls(config, Resolved.from_json(data.get("resolved")),
                   **{key: data.get(key) for key in _OUTCOME_KEYS}, schema=schema)

    @classmethod
    def read(cls, path: str | os.PathLike, fix: str = "stylize the run again") -> RunRecord | None:
        """The record in ``path`` (a run folder's config.json); None when there is none.

        Args:
            path: the file.
            fix: what the message says to do about an unreadable record.

        Raises:
            ConfigError: the file is not readable JSON, or not a record this version reads.
        """
        path = Path(path)
        if not path.is_file():
            return None
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError) as error:
            raise ConfigError(f"{path} is not readable JSON ({error}); {fix}") from None
        if not isinstance(data, dict):
            raise ConfigError(f"{path} is not a run record (a JSON object); {fix}")
        return cls.from_json(data, path)

    def write(self, path: str | os.PathLike) -> None:
        """Write the record as JSON to ``path`` (a run folder's config.json), atomically."""
        write_json(path, self.to_json())
