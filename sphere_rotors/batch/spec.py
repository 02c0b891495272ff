"""A campaign spec: distributions over the scenario's keys, a seed and a number of cases; the
cases drawn from it (each from its own generator) and written as scenario files."""

from __future__ import annotations

import hashlib
import json
import math
import re
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..io.atomic import write_atomic
from ..io.scenario_files import (
    ScenarioError,
    eval_expression,
    move_deprecated_keys,
    parse_scenario,
    read_toml_text,
    toml_text,
)
from ..planning.params import ParameterError
from ..planning.schema import VECTOR_SIZE, nearest_key, option_named, options_of, unknown_keys
from ..planning.state import MAX_ANGLE, MAX_POSITION, STATE_NAMES
from ..simulation.scenario import SECTIONS
from ..simulation.settings import MOVED_KEYS


class CampaignError(ValueError):
    """A campaign spec or output folder cannot be used (the message names the field or path)."""


#: Distribution kinds of a spec entry written as a one-key table (``{uniform = [lo, hi]}``).
DISTRIBUTIONS = ("uniform", "loguniform", "choice", "grid", "mixture")
#: How far a mixture's weights may sum from 1 (they are written as decimals).
MIXTURE_WEIGHT_TOL = 1e-9
#: Keys of ``[goal]`` besides the state: the goal's position relative to the start, in polar form.
GOAL_POLAR = ("distance", "bearing")
_TOP = {"name", "description", "seed", "cases", "start", "goal", *SECTIONS}
#: Spec format version (in campaign.json).
SPEC_VERSION = 1
#: Largest seed: a row stores it as a signed 64-bit integer (Parquet int64).
MAX_SEED = 2**63 - 1
#: Most cases of one campaign (a case is a scenario file, a task and a row: a million of them
#: is gigabytes of case files and an unusable Dask graph).
MAX_CASES = 100_000


def _section_kinds() -> dict[str, dict[str, str]]:
    """The keys a spec section accepts and their value kinds (the scenario's own sections)."""
    state = dict.fromkeys(STATE_NAMES, "float")
    out = {"start": state, "goal": {**state, **dict.fromkeys(GOAL_POLAR, "float")}}
    for name, cls in SECTIONS.items():
        out[name] = {o.name: o.kind for o in options_of(cls)}
    return out


SECTION_KINDS = _section_kinds()


@dataclass(frozen=True)
class Distribution:
    """One spec entry: a constant, or a distribution to draw from.

    Attributes
    ----------
    kind : str
        ``constant``, ``uniform`` (on [lo, hi]), ``loguniform`` (log-uniform on [lo, hi], lo > 0),
        ``choice`` (uniformly one of ``values``), ``grid`` (every value, crossed with the other
        grids; case ``i`` takes grid point ``i mod size``) or ``mixture`` (one of ``parts``
        drawn with its weight, then a value from it).
    values : tuple
        The constant, the bounds, or the list; of a mixture, every value its parts can give.
    parts : tuple of (float, Distribution)
        A mixture's weights (summing to 1) and distributions (none of them a grid or mixture).
    """

    kind: str
    values: tuple
    parts: tuple[tuple[float, Distribution], ...] = ()

    def draw(self, rng: np.random.Generator) -> Any:
        """A value for one case (grids are resolved by :meth:`CampaignSpec.case`)."""
        if self.kind == "constant":
            return self.values[0]
        if self.kind == "uniform":
            return float(rng.uniform(self.values[0], self.values[1]))
        if self.kind == "loguniform":
            lo, hi = math.log(self.values[0]), math.log(self.values[1])
            return float(math.exp(rng.uniform(lo, hi)))
        if self.kind == "choice":
            return self.values[int(rng.integers(len(self.values)))]
        if self.kind == "mixture":  # one uniform number picks the part, the part then draws
            u, acc = float(rng.uniform()), 0.0
            for w, part in self.parts[:-1]:
                acc += w
                if u < acc:
                    return part.draw(rng)
            return self.parts[-1][1].draw(rng)
        raise AssertionError(f"grid entries are not drawn: {self}")


def _value(v: Any, kind: str, where: str) -> Any:
    if kind == "float":
        if isinstance(v, bool) or not isinstance(v, int | float | str):
            raise CampaignError(f"{where}: expected a number, got {v!r}")
        x = eval_expression(v, where) if isinstance(v, str) else float(v)
        if not math.isfinite(x):
            raise CampaignError(f"{where}: must be finite, got {x}")
        return x
    if kind == "vector":  # a list, as a scenario file writes it
        if not isinstance(v, list) or len(v) != VECTOR_SIZE:
            raise CampaignError(f"{where}: expected a list of {VECTOR_SIZE} numbers, got {v!r}")
        return [_value(x, "float", f"{where}[{i}]") for i, x in enumerate(v)]
    if kind == "int":
        if isinstance(v, bool) or not isinstance(v, int):
            raise CampaignError(f"{where}: expected an integer, got {v!r}")
        return v
    if kind == "bool":
        if not isinstance(v, bool):
            raise CampaignError(f"{where}: expected true or false, got {v!r}")
        return v
    if not isinstance(v, str):
        raise CampaignError(f"{where}: expected a string, got {v!r}")
    return v


def parse_distribution(v: Any, kind: str, where: str) -> Distribution:
    """A spec entry: a plain value (constant) or ``{uniform | loguniform | choice | grid = ...}``."""
    if not isinstance(v, dict):
        try:
            return Distribution("constant", (_value(v, kind, where),))
        except ScenarioError as e:
            raise CampaignError(str(e)) from None
    if len(v) != 1 or next(iter(v)) not in DISTRIBUTIONS:
        near = nearest_key(str(next(iter(v))), DISTRIBUTIONS) if len(v) == 1 else None
        raise CampaignError(
            f"{where}: a distribution is a table with one key of {', '.join(DISTRIBUTIONS)}, "
            f"got {v!r}" + ("" if near is None else f" (did you mean {near!r}?)")
        )
    dist, arg = next(iter(v.items()))
    if not isinstance(arg, list) or not arg:
        raise CampaignError(f"{where}: {dist} needs a non-empty list, got {arg!r}")
    if dist == "mixture":
        return _mixture(arg, kind, where)
    if dist in ("uniform", "loguniform") and kind != "float":
        raise CampaignError(f"{where}: {dist} needs a real-valued key; use choice or grid")
    try:
        vals = tuple(_value(a, kind, f"{where}.{dist}[{j}]") for j, a in enumerate(arg))
    except ScenarioError as e:
        raise CampaignError(str(e)) from None
    if dist in ("uniform", "loguniform"):
        if len(vals) != 2 or vals[0] > vals[1]:
            raise CampaignError(f"{where}: {dist} = [lo, hi] with lo <= hi, got {arg!r}")
        if dist == "loguniform" and vals[0] <= 0:
            raise CampaignError(f"{where}: loguniform bounds must be positive, got {arg!r}")
    return Distribution(dist, vals)


def _mixture(arg: list, kind: str, where: str) -> Distribution:
    """``mixture = [[weight, distribution], ...]``: positive weights summing to 1, each part a
    constant or a uniform, loguniform or choice table (a grid or a mixture has no place in one)."""
    parts = []
    for j, item in enumerate(arg):
        at = f"{where}.mixture[{j}]"
        if not isinstance(item, list) or len(item) != 2:
            raise CampaignError(f"{at}: expected [weight, distribution], got {item!r}")
        w, d = item
        if isinstance(w, bool) or not isinstance(w, int | float) or not 0 < w <= 1:
            raise CampaignError(f"{at}: the weight must be a number in (0, 1], got {w!r}")
        if isinstance(d, dict) and len(d) == 1 and next(iter(d)) in ("grid", "mixture"):
            raise CampaignError(f"{at}: a part of a mixture cannot be a {next(iter(d))}")
        parts.append((float(w), parse_distribution(d, kind, at)))
    total = math.fsum(w for w, _ in parts)
    if abs(total - 1.0) > MIXTURE_WEIGHT_TOL:
        raise CampaignError(f"{where}: the mixture's weights sum to {total:g}, not 1")
    values = tuple(v for _, d in parts for v in d.values)
    return Distribution("mixture", values, tuple(parts))


def _state_bound(section: str, key: str) -> tuple[float, float, str]:
    """(lo, hi, unit) that a value of a ``[start]`` or ``[goal]`` key may take (those of
    :func:`~sphere_rotors.planning.state.check_state`; a distance is not negative)."""
    if key in ("x", "y"):
        return -MAX_POSITION, MAX_POSITION, "m"
    if key == "distance":
        return 0.0, MAX_POSITION, "m"
    return -MAX_ANGLE, MAX_ANGLE, "rad"


def check_values(section: str, key: str, dist: Distribution) -> None:
    """Every value ``dist`` can give (its constant, bounds or list) must be allowed for the key:
    the option's declared range, or the state's bounds; else :class:`CampaignError` naming
    ``[section] key``. This is checked before any case is drawn, so a spec cannot make the
    generator overflow (``uniform = [-1.7e308, 1.7e308]``) nor yield cases that all fail."""
    where = f"[{section}] {key}"
    if section in ("start", "goal"):
        lo, hi, unit = _state_bound(section, key)
        for v in dist.values:
            if not lo <= v <= hi:
                raise CampaignError(
                    f"{where}: {v:g} is outside the supported range [{lo:g}, {hi:g}] {unit}"
                )
        return
    opt = option_named(SECTIONS[section], key)
    for v in dist.values:
        try:
            opt.check(v)
        except ParameterError as e:
            raise CampaignError(f"{where}: {e}") from None


#: Where a moved key (:data:`~sphere_rotors.simulation.settings.MOVED_KEYS`) was first declared:
#: (new section, key) → (old section, key).
_FIRST_PLACE = {new: old for old, new in MOVED_KEYS.items()}


def _first_spelling(data: dict) -> dict:
    """``data`` with every moved key back in the section it was first declared in: a spec's hash
    and draw order do not depend on which spelling it uses, so its cases stay the same and its
    campaign folder resumes across the move."""
    out = dict(data)
    for (new_s, key), (old_s, old_key) in _FIRST_PLACE.items():
        table = out.get(new_s)
        if isinstance(table, dict) and key in table:
            out[new_s] = {k: v for k, v in table.items() if k != key}
            if not out[new_s]:
                del out[new_s]
            out[old_s] = {**out.get(old_s, {}), old_key: table[key]}
    return out


def _draw_place(section: str, key: str, position: int) -> tuple[int, int | str]:
    """The sort key of a spec entry in the canonical draw order: sections in file order, start
    and goal keys in state order, other keys by name; a moved key in its first place."""
    section, key = _FIRST_PLACE.get((section, key), (section, key))
    return list(SECTION_KINDS).index(section), position if section in ("start", "goal") else key


def spec_hash(data: dict) -> str:
    """SHA-256 of the spec's canonical JSON without ``cases`` (raising ``cases`` extends a
    campaign: case ``i`` depends on the seed and ``i`` only), moved keys in their first place
    (:func:`_first_spelling`)."""
    body = {k: v for k, v in _first_spelling(data).items() if k != "cases"}
    try:
        text = json.dumps(body, sort_keys=True, separators=(",", ":"), allow_nan=False)
    except (TypeError, ValueError) as e:
        raise CampaignError(
            f"spec holds a value that is not a number, string or list: {e}"
        ) from None
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def case_rng(seed: int, case_id: int) -> np.random.Generator:
    """The generator of case ``case_id``: ``SeedSequence(seed).spawn(n)[case_id]`` for any n."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(case_id,)))


@dataclass(frozen=True)
class CampaignSpec:
    """A parsed campaign spec.

    Attributes
    ----------
    name, description : str
    seed : int
        Root of every case's generator (:func:`case_rng`).
    cases : int
        Number of cases (ids 0 .. cases − 1).
    entries : tuple of (section, key, Distribution)
        In the canonical draw order: start and goal in state order (then ``distance``,
        ``bearing``), robot, planner and simulation keys sorted by name. The draws of a case do
        not depend on the order of the keys in the file.
    data : dict
        The spec as read (its hash is :attr:`hash`).
    """

    name: str
    description: str
    seed: int
    cases: int
    entries: tuple[tuple[str, str, Distribution], ...]
    data: dict = field(repr=False)
    path: Path | None = None

    @property
    def hash(self) -> str:
        return spec_hash(self.data)

    @property
    def grid(self) -> list[tuple[str, str, tuple]]:
        return [(s, k, d.values) for s, k, d in self.entries if d.kind == "grid"]

    @property
    def grid_size(self) -> int:
        return math.prod(len(v) for _, _, v in self.grid)

    def case_name(self, case_id: int) -> str:
        return f"{self.name}_{case_id:05d}"

    def case(self, case_id: int) -> dict:
        """The scenario dict of case ``case_id`` (the TOML of :func:`toml_text`; parse it with
        :func:`sphere_rotors.io.scenario_files.parse_scenario`)."""
        if not 0 <= case_id < self.cases:
            raise CampaignError(f"case id {case_id} outside 0..{self.cases - 1}")
        rng = case_rng(self.seed, case_id)
        grid = self.grid
        point: dict[tuple[str, str], Any] = {}
        if grid:  # mixed radix, the last grid entry varying fastest
            j = case_id % self.grid_size
            for s, k, vals in reversed(grid):
                j, r = divmod(j, len(vals))
                point[(s, k)] = vals[r]
        values: dict[str, dict[str, Any]] = {s: {} for s in SECTION_KINDS}
        for s, k, d in self.entries:
            values[s][k] = point[(s, k)] if d.kind == "grid" else d.draw(rng)
        start = [values["start"].get(n, 0.0) for n in STATE_NAMES]
        g = values["goal"]
        goal = [g.get(n, 0.0) for n in STATE_NAMES]
        if "distance" in g or "bearing" in g:
            d, b = g.get("distance", 0.0), g.get("bearing", 0.0)
            goal[3], goal[4] = start[3] + d * math.cos(b), start[4] + d * math.sin(b)
        out: dict[str, Any] = {
            "name": self.case_name(case_id),
            "description": f"case {case_id} of campaign {self.name} (seed {self.seed}, spec "
            f"{self.hash[:12]})",
            "start": start,
            "goal": goal,
        }
        for s in SECTIONS:
            if values[s]:
                out[s] = dict(values[s])
        return out


def parse_spec(data: dict, *, name: str = "campaign", path: Path | None = None) -> CampaignSpec:
    """Validate a campaign spec given as a dict (the parsed TOML)."""
    unknown = unknown_keys(data, sorted(_TOP))
    if unknown:
        raise CampaignError(unknown)
    nm = data.get("name", name)
    if not isinstance(nm, str) or not re.fullmatch(r"[A-Za-z0-9_.-]+", nm):
        raise CampaignError(f"name: letters, digits, '_', '-', '.' only, got {nm!r}")
    desc = data.get("description", "")
    if not isinstance(desc, str):
        raise CampaignError(f"description: expected a string, got {desc!r}")
    seed = data.get("seed")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise CampaignError(f"seed: a non-negative integer is required, got {seed!r}")
    if seed > MAX_SEED:
        raise CampaignError(f"seed: at most 2**63 - 1 = {MAX_SEED} (a row stores it as a 64-bit "
                            f"integer), got {seed}")  # fmt: skip
    try:
        tables = move_deprecated_keys(data, "" if path is None else path.name)
    except ScenarioError as e:
        raise CampaignError(str(e)) from None
    placed: list[tuple[tuple[int, int | str], tuple[str, str, Distribution]]] = []
    for section, kinds in SECTION_KINDS.items():
        table = tables.get(section, {})
        if not isinstance(table, dict):
            raise CampaignError(f"[{section}] must be a table")
        bad = unknown_keys(table, kinds)
        if bad:
            raise CampaignError(f"[{section}]: {bad}")
        if section == "goal" and set(GOAL_POLAR) & set(table) and {"x", "y"} & set(table):
            raise CampaignError("[goal]: give x, y or distance, bearing (relative to the start)")
        for i, key in enumerate(kinds):
            if key in table:
                where = f"[{section}] {key}"
                dist = parse_distribution(table[key], kinds[key], where)
                check_values(section, key, dist)
                placed.append((_draw_place(section, key, i), (section, key, dist)))
    entries = [e for _, e in sorted(placed, key=lambda p: p[0])]
    grid = math.prod(len(d.values) for _, _, d in entries if d.kind == "grid")
    has_grid = any(d.kind == "grid" for _, _, d in entries)
    cases = data.get("cases", grid if has_grid else None)
    if isinstance(cases, bool) or not isinstance(cases, int) or cases < 1:
        raise CampaignError(f"cases: a positive integer is required, got {cases!r}")
    if cases > MAX_CASES:
        raise CampaignError(f"cases: at most {MAX_CASES}, got {cases} (split the study into "
                            "several campaigns)")  # fmt: skip
    spec = CampaignSpec(name=nm, description=desc, seed=seed, cases=cases,
                        entries=tuple(entries), data=data, path=path)  # fmt: skip
    spec_hash(data)  # every value must be JSON-representable
    try:  # the fixed parts must make a valid scenario; drawn values are checked per case
        parse_scenario(spec.case(0))
    except ScenarioError as e:
        if not any(d.kind != "constant" for _, _, d in entries):
            raise CampaignError(f"case 0 is not a valid scenario: {e}") from None
    return spec


def load_spec(path: str | Path) -> CampaignSpec:
    """Read and validate a campaign spec file, or a shipped one by name."""
    p = Path(path)
    try:
        found = p.is_file()
    except OSError as e:  # a name too long for the file system, say
        raise CampaignError(f"no campaign spec {str(path)[:80]!r}... ({e.strerror})") from None
    if not found:
        shipped = CAMPAIGN_DIR / (p.name if p.suffix == ".toml" else f"{p.name}.toml")
        if not shipped.is_file():
            names = ", ".join(q.stem for q in sorted(CAMPAIGN_DIR.glob("*.toml")))
            raise CampaignError(f"no campaign spec {str(path)!r} (shipped: {names})")
        p = shipped
    try:
        data = tomllib.loads(read_toml_text(p))
    except ScenarioError as e:
        raise CampaignError(str(e)) from None
    except tomllib.TOMLDecodeError as e:
        raise CampaignError(f"{p}: malformed TOML: {e}") from None
    except RecursionError:
        raise CampaignError(f"{p}: malformed TOML: nested too deeply") from None
    except (OSError, UnicodeDecodeError) as e:
        raise CampaignError(f"{p}: cannot read: {e}") from None
    try:
        return parse_spec(data, name=p.stem, path=p)
    except CampaignError as e:
        raise CampaignError(f"{p.name}: {e}") from None


CAMPAIGN_DIR = Path(__file__).resolve().parent / "campaigns"


def write_cases(spec: CampaignSpec, folder: str | Path, ids: Sequence[int] | None = None) -> int:
    """Write the scenario file of every case (or of ``ids``) into ``folder`` as
    ``<name>_<id>.toml``; files already there with the same text are left alone. Returns how
    many were written."""
    folder = Path(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError):
        raise CampaignError(f"{str(folder)!r} exists and is not a folder") from None
    except OSError as e:
        raise CampaignError(f"{str(folder)!r}: cannot create it ({e.strerror})") from None
    n = 0
    for i in range(spec.cases) if ids is None else ids:
        p = folder / f"{spec.case_name(i)}.toml"
        text = toml_text(spec.case(i))
        try:
            if p.is_file() and not p.is_symlink() and p.read_text(encoding="utf-8") == text:
                continue
            write_atomic(p, text)  # a link in its place is replaced, its target untouched
        except (OSError, UnicodeDecodeError) as e:
            raise CampaignError(f"{p}: cannot write the case file ({e})") from None
        n += 1
    return n
