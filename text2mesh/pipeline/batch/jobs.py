"""The jobs of a batch: read from a CSV, JSONL or YAML file, or the cross product of a folder.

Every row names a ``mesh`` and a target (``prompt``, ``image`` and/or ``target_mesh``) and may set
any stylize setting by its name (``iterations``, ``seed``, ``preset``, ``encoder``, ``anchor`` ...,
the flag's name with ``_`` or ``-``). Settings a row leaves out come from the batch's command line,
then from the defaults. Relative paths are relative to the jobs file.

A job's id is derived from its resolved settings (the mesh file's path included), so the same job
always lands in the same folder ``DIR/<id>/``; that is what lets a rerun skip finished jobs and
resume interrupted ones. An optional ``id`` column names a job's folder instead.
"""

from __future__ import annotations

import csv
import dataclasses
import difflib
import hashlib
import json
import re
import warnings
from dataclasses import dataclass
from pathlib import Path

import yaml

from text2mesh.cli_flags import leaf_values
from text2mesh.config_dicts import config_from_leaves, config_to_dict
from text2mesh.config_fields import leaf_fields, setting_of
from text2mesh.encoders.demo.vocabulary import check_demo_prompt
from text2mesh.errors import ConfigError, Text2MeshError
from text2mesh.io.formats import READABLE, format_of
from text2mesh.pipeline.settings.presets import apply_preset
from text2mesh.pipeline.settings.stylize import BATCH_OWNED, NOT_IN_JOB_ID, StylizeConfig, validate_config

__all__ = ["JOB_FORMATS", "BATCH_OWNED", "Job", "read_jobs", "folder_jobs", "make_job",
           "batch_jobs", "with_batch_settings"]

JOB_FORMATS = (".csv", ".jsonl", ".yaml", ".yml")
"""A job's outcome in its run folder (status done, stopped or failed); done jobs are not run again."""

_PATH_FIELDS = ("mesh", "image", "target_meshes", "clip_weights")
_LEAVES = leaf_fields(StylizeConfig)
# A row's keys: field names, and the flags' names where they differ (target_mesh -> target_meshes).
_KEYS = {name: name for name in _LEAVES}
_KEYS.update({setting_of(f).flag.lstrip("-").replace("-", "_"): name
              for name, (f, _) in _LEAVES.items() if setting_of(f).flag})


@dataclass(frozen=True)
class Job:
    """One stylize run of a batch.

    Attributes:
        id: the folder name of its run, stable across invocations.
        config: its settings, without the batch-owned ones (``out``, ``resume``, ...).
        given: names of the settings set explicitly (they win over a preset).
        source: where it was defined, for messages (``jobs.csv row 3``).
    """

    id: str
    config: StylizeConfig
    given: frozenset[str]
    source: str

    @property
    def target(self) -> str:
        """The job's target as a person reads it: its prompt, else its image's or target mesh's name."""
        config = self.config
        if config.prompt is not None:
            return config.prompt
        if config.regions:
            return "; ".join(f"{name}: {prompt}" for name, prompt in config.regions)
        return Path(config.image).name if config.image else ", ".join(Path(p).name for p in config.target_meshes)


def _slug(text: str, limit: int = 32) -> str:
    return re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-")[:limit].strip("-") or "job"


LATER_SETTINGS = {"material": "diffuse", "architecture": "nsf", "displacement": "normal"}
"""Settings added after job ids were first given, left out of a job's digest while at these defaults: a batch
folder made before them keeps its jobs' ids (and its finished jobs), and a job that uses one gets an id of its own."""


def _digest(config: StylizeConfig) -> str:
    settings = config_to_dict(config)
    for section in (settings, *(v for v in settings.values() if isinstance(v, dict))):
        for name in BATCH_OWNED | NOT_IN_JOB_ID:  # what the batch decides, how a run is shown
            section.pop(name, None)
        for name, default in LATER_SETTINGS.items():
            if name in section and section[name] == default:
                del section[name]
    return hashlib.sha256(json.dumps(settings, sort_keys=True).encode()).hexdigest()[:10]


def _convert(value, name: str, where: str):
    """A row's value as the type of setting ``name`` (CSV cells are strings, JSON/YAML values typed)."""
    f, kind = _LEAVES[name]
    if value is None:
        if f.default is None:
            return None
        raise ConfigError(f"{where}: {name} cannot be empty")
    try:
        if setting_of(f).repeated:
            return _region_pairs(value)
        if kind is bool:
            if isinstance(value, bool):
                return value
            words = {"true": True, "yes": True, "1": True, "false": False, "no": False, "0": False}
            return words[str(value).strip().lower()]
        if kind is int:
            if isinstance(value, bool) or (isinstance(value, float) and not value.is_integer()):
                raise ValueError
            return int(value)
        if kind is float:
            if isinstance(value, bool):
                raise ValueError
            return float(value)
        if kind is str:
            if isinstance(value, (list, dict)):
                raise ValueError
            return str(value)
        items = value if isinstance(value, (list, tuple)) else None
        (item_type, *_) = kind.__args__
        if items is None:
            text = str(value)
            items = [p.strip() for p in text.split(";")] if item_type is str else text.replace(",", " ").split()
        return tuple(item_type(item) for item in items)
    except (ValueError, KeyError, TypeError):
        shown = {bool: "true or false", int: "an integer", float: "a number", str: "a text"}.get(kind, "a list")
        if setting_of(f).repeated:
            shown = "NAME=PROMPT pairs separated by ';' (or a mapping of names to prompts)"
        raise ConfigError(f"{where}: {name} must be {shown}, got {value!r}") from None


def _region_pairs(value) -> tuple[tuple[str, str], ...]:
    """``region`` of a row: ``{name: prompt}`` or ``[[name, prompt], ...]`` (JSON, YAML), or the text
    ``name=prompt; name=prompt`` (a CSV cell)."""
    if isinstance(value, dict):
        pairs = list(value.items())
    elif isinstance(value, (list, tuple)):
        pairs = [tuple(pair) for pair in value]
    else:
        pairs = [tuple(part.split("=", 1)) for part in str(value).split(";") if part.strip()]
    if not pairs or any(len(pair) != 2 or not all(isinstance(item, str) for item in pair) for pair in pairs):
        raise ValueError
    return tuple((name.strip(), prompt.strip()) for name, prompt in pairs)


def make_job(row: dict, base: StylizeConfig, base_given: set[str], folder: Path, where: str) -> Job:
    """One job from a row of settings over the batch's command-line settings ``base``.

    Args:
        row: setting name -> value (strings from a CSV cell, typed values from JSON or YAML).
        base: the batch's settings (its command line), without mesh and target.
        base_given: the settings its command line set explicitly.
        folder: the folder relative paths of the row are relative to.
        where: the row's place, for messages.

    Raises:
        ConfigError: an unknown or batch-owned setting, a value of the wrong type, invalid settings.
    """
    values = {name: value for name, (_, value) in leaf_values(base).items()}
    for name in _PATH_FIELDS:  # the command line's paths are relative to where it was typed
        values[name] = _absolute_paths(values[name], Path.cwd())
    given = set(base_given)
    job_id = None
    for key, value in row.items():
        key = str(key).strip().replace("-", "_")
        if key == "id":
            job_id = str(value).strip()
            if not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9._-]{0,99}", job_id):
                raise ConfigError(f"{where}: id {job_id!r} is not a folder name (letters, digits, '.', '_', '-')")
            continue
        name = _setting(key, where)
        value = _convert(value, name, where)
        if name == "regions":  # index files (@FILE) are relative to the jobs file too
            value = tuple(("@" + _absolute_paths(n[1:], folder) if n.startswith("@") else n, p) for n, p in value)
        values[name] = _absolute_paths(value, folder) if name in _PATH_FIELDS else value
        given.add(name)
    if not values["mesh"]:
        raise ConfigError(f"{where}: no mesh; every job needs a mesh column")
    config = config_from_leaves(StylizeConfig, values, where)
    try:
        resolved = apply_preset(config, given)
        validate_config(resolved)
        _check_prompts(resolved)
    except Text2MeshError as error:
        raise ConfigError(f"{where}: {error}") from None
    if job_id is None:
        mesh_name = Path(config.mesh).name.split(".")[0]
        job_id = f"{_slug(mesh_name, 24)}-{_slug(_target_text(resolved))}-{_digest(resolved)}"
    return Job(job_id, config, frozenset(given), where)


def _setting(key: str, where: str, kind: str = "setting") -> str:
    """The stylize setting a row's key (or a CSV column) names; ConfigError for an unknown or batch-owned one."""
    name = _KEYS.get(key)
    if name is None:
        close = difflib.get_close_matches(key, [*_KEYS, "id"], n=1, cutoff=0.7)
        hint = f" (did you mean {close[0]}?)" if close else ""
        raise ConfigError(f"{where}: unknown {kind} {key!r}{hint}; the columns are mesh, prompt, image, target_mesh, "
                          f"id and stylize settings by name (iterations, seed, preset, ...)")
    if name in BATCH_OWNED:
        raise ConfigError(f"{where}: {key} is set by the batch for every job; drop the column")
    return name


def _check_prompts(config: StylizeConfig) -> None:
    """Refuse, before any job runs, a prompt the demo encoder guiding the job cannot read."""
    if config.clip.encoder != "demo":
        return  # an open_clip tokenizer reads any text
    with warnings.catch_warnings():  # unknown words are said by the job itself when it runs
        warnings.simplefilter("ignore")
        for flag, text in (("prompt", config.prompt), ("geometry_prompt", config.geometry_prompt),
                           *((f"region {name}", prompt) for name, prompt in config.regions)):
            if text is not None:
                check_demo_prompt(text, flag, config.clip.allow_unknown_words)


def _absolute_paths(value, folder: Path):
    """A path setting (one path, a tuple of them, or None/empty) made absolute against ``folder``."""
    if not value:
        return value
    paths = value if isinstance(value, tuple) else (value,)
    resolved = tuple(str((folder / Path(p).expanduser()).absolute()) for p in paths)
    return resolved if isinstance(value, tuple) else resolved[0]


def _target_text(config: StylizeConfig) -> str:
    if config.prompt:
        return config.prompt
    if config.regions:
        return " ".join(prompt for _, prompt in config.regions)
    if config.image:
        return Path(config.image).stem
    return "-".join(Path(p).name.split(".")[0] for p in config.target_meshes)


def _rows(path: Path) -> list[tuple[str, dict]]:
    """``(where, row)`` of each job in a jobs file."""
    suffix = path.suffix.lower()
    text = path.read_text(encoding="utf-8")
    if suffix == ".csv":
        reader = csv.DictReader(text.splitlines())
        columns = [column.strip().replace("-", "_") for column in reader.fieldnames or ()]
        header = f"{path.name} line 1"
        if not any(column in _KEYS for column in columns):
            raise ConfigError(f"{header}: a jobs CSV needs a header row with a mesh column (mesh,prompt,...)")
        for column in columns:  # a header's mistake is its line's, not each row's (nor hidden by empty cells)
            if column and column != "id":
                _setting(column, header, "column")
        if "mesh" not in columns:
            raise ConfigError(f"{header}: a jobs CSV needs a mesh column (mesh,prompt,...)")
        rows = []
        for row in reader:
            if None in row:
                raise ConfigError(f"{path} line {reader.line_num}: more cells than the header has columns")
            cells = {k.strip(): v.strip() for k, v in row.items() if k and v is not None and v.strip()}
            if cells:
                rows.append((f"{path.name} line {reader.line_num}", cells))
        return rows
    if suffix == ".jsonl":
        rows = []
        for number, line in enumerate(text.splitlines(), start=1):
            if not line.strip():
                continue
            try:
                row = json.loads(line)
            except json.JSONDecodeError as error:
                raise ConfigError(f"{path} line {number}: not JSON ({error.msg})") from None
            if not isinstance(row, dict):
                raise ConfigError(f"{path} line {number}: each line must be a JSON object of settings")
            rows.append((f"{path.name} line {number}", row))
        return rows
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as error:
        raise ConfigError(f"{path}: not YAML ({str(error).splitlines()[0]})") from None
    if isinstance(data, dict) and isinstance(data.get("jobs"), list):
        data = data["jobs"]
    if not isinstance(data, list) or not all(isinstance(row, dict) for row in data):
        raise ConfigError(f"{path}: a jobs YAML is a list of mappings of settings (or jobs: [...])")
    return [(f"{path.name} job {number}", row) for number, row in enumerate(data, start=1)]


def _unique(jobs: list[Job]) -> list[Job]:
    seen: dict[str, Job] = {}
    for job in jobs:
        if job.id in seen:
            raise ConfigError(f"{seen[job.id].source} and {job.source} are the same job ({job.id}); "
                              f"drop one, or give them different seeds")
        seen[job.id] = job
    if not jobs:
        raise ConfigError("the batch has no jobs")
    return jobs


def read_jobs(path, base: StylizeConfig, base_given: set[str]) -> list[Job]:
    """The jobs of a CSV, JSONL or YAML file, over the batch's command-line settings.

    Raises:
        ConfigError: an unreadable file, an unknown format, a bad row; nothing has run then.
    """
    path = Path(path)
    if path.suffix.lower() not in JOB_FORMATS:
        raise ConfigError(f"{path}: jobs files are {', '.join(JOB_FORMATS)}; got {path.suffix or 'no extension'}")
    if not path.is_file():
        raise ConfigError(f"{path}: no such jobs file")
    try:
        rows = _rows(path)
    except (OSError, UnicodeDecodeError) as error:
        raise ConfigError(f"{path}: not readable as text ({error})") from None
    folder = path.absolute().parent
    return _unique([make_job(row, base, base_given, folder, where) for where, row in rows])


def folder_jobs(folder, prompts_file, seeds: tuple[int, ...], base: StylizeConfig, base_given: set[str]) -> list[Job]:
    """The cross product mesh x prompt x seed: every mesh file of ``folder`` (recursively, sorted).

    Args:
        folder: a folder of mesh files.
        prompts_file: a text file of prompts, one per line (blank lines and ``#`` comments skipped).
        seeds: the seeds of each (mesh, prompt); empty: the batch's ``--seed``.
        base: the batch's command-line settings; base_given: those set explicitly.
    """
    folder, prompts_file = Path(folder), Path(prompts_file)
    if not folder.is_dir():
        raise ConfigError(f"--from-folder {folder}: no such folder")
    if not prompts_file.is_file():
        raise ConfigError(f"--prompts {prompts_file}: no such file (one prompt per line)")
    meshes = sorted(p for p in folder.rglob("*") if p.is_file() and format_of(p.name)[0] in READABLE)
    if not meshes:
        raise ConfigError(f"--from-folder {folder}: no mesh files in it ({', '.join(READABLE)})")
    if any(seed < 0 for seed in seeds):
        raise ConfigError(f"--seeds must be integers >= 0, got {' '.join(map(str, seeds))}")
    prompts = [line.strip() for line in prompts_file.read_text(encoding="utf-8").splitlines()
               if line.strip() and not line.lstrip().startswith("#")]
    if not prompts:
        raise ConfigError(f"--prompts {prompts_file}: no prompts in it (one per line)")
    rows = []
    for mesh in meshes:
        for number, prompt in enumerate(prompts, start=1):
            for seed in seeds or (base.optimizer.seed,):
                rows.append((f"{mesh.name} x prompt {number} x seed {seed}",
                             {"mesh": str(mesh.absolute()), "prompt": prompt, "seed": seed}))
    return _unique([make_job(row, base, base_given, Path.cwd(), where) for where, row in rows])


def batch_jobs(jobs_file, from_folder, prompts_file, seeds: tuple[int, ...], base: StylizeConfig,
               base_given: set[str]) -> list[Job]:
    """The jobs of ``batch``'s command line: a jobs file, or ``--from-folder`` with ``--prompts`` (and ``--seeds``)."""
    if (jobs_file is None) == (from_folder is None):
        raise ConfigError("give a jobs file (batch JOBS --out DIR) or --from-folder MESHES --prompts FILE")
    if from_folder is None:
        if prompts_file is not None or seeds:
            raise ConfigError("--prompts and --seeds go with --from-folder; a jobs file's rows set them")
        return read_jobs(jobs_file, base, base_given)
    if prompts_file is None:
        raise ConfigError("--from-folder needs --prompts FILE (one prompt per line)")
    return folder_jobs(from_folder, prompts_file, seeds, base, base_given)


def with_batch_settings(job: Job, run_dir: Path, device: str) -> StylizeConfig:
    """The job's settings as its batch runs them: into ``run_dir``, on ``device``, without a progress bar."""
    output = dataclasses.replace(job.config.output, progress=False)
    return dataclasses.replace(job.config, out=str(run_dir), overwrite=True, device=device, output=output)
