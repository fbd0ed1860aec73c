"""The cell state file: what the calibration procedures found, and how and when they found it.

One JSON file per cell, ``recordings/<cell name>/cell_state.json`` by default (the folder can be
chosen, e.g. with the trees' ``--state DIR``). It holds the three results that later procedures need:

* ``T_R_h``          the operator's taught target pose (``trees/teach.py``), F_R, m
* ``T_R_h_refined``  the refined target ``T~_R_h`` of Eq. (1) (``trees/refine_target.py``), F_R, m,
                     with the z-axis-aligned start pose and the whole grid of measurements
* ``z_min``          the minimum unplug height (``trees/find_zmin.py``), m, with every step measured

Each entry carries ``obtained``: the procedure, its parameters, the driver, the seed, the cell time
at which it was obtained, a UTC timestamp and the software versions. Writing a result clears the
results derived from the one it replaces (a new teach clears the refinement and z_min; a new
refinement clears z_min), so the file never pairs a z_min with a target it was not measured from.

Writes are atomic: the JSON goes to a temporary file in the same folder, is flushed and fsynced, and
replaces the old file with ``os.replace``; a reader sees the old file or the new one, never half.
Loading validates every field and raises :class:`CellStateError` naming the file and the field.

The module also gives the one lookup of the sim grasp a state was taught at (``SIM_TEACH_GRASP``,
``teach_grasp_of``) and the ``Calibration`` (T_R_h, T~_R_h, z_min) procedures take from a state.

This module is plain Python + numpy (no behaviours, no trees), so any tool can read the file.
"""
from __future__ import annotations

import datetime as _dt
import json
import math
import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Optional

import numpy as np

from drivers import frames

#: Value of the ``format`` field; identifies a vtinsert cell state file.
FORMAT = "vtinsert.cell_state"
#: Layout version; a reader refuses other versions.
FORMAT_VERSION = 1
#: File name inside the cell's recordings folder.
STATE_FILENAME = "cell_state.json"
#: Where the recordings folders live by default (this package's folder).
RECORDINGS_ROOT = Path(__file__).resolve().parent


class CellStateError(ValueError):
    """The cell state file is missing, unreadable, or a field is missing or malformed."""


def default_state_dir(cell_name: str) -> Path:
    """``recordings/<cell name>/``."""
    if not cell_name or "/" in cell_name or cell_name in (".", ".."):
        raise ValueError(f"cell name {cell_name!r} cannot name a recordings folder")
    return RECORDINGS_ROOT / cell_name


def state_path(state_dir: os.PathLike | str) -> Path:
    """The state file inside ``state_dir``."""
    return Path(state_dir) / STATE_FILENAME


def utc_now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


# --- entries -----------------------------------------------------------------------------------------
@dataclass
class Obtained:
    """How and when a result was obtained."""

    procedure: str  # e.g. "trees/refine_target.py"
    parameters: dict  # every parameter of the procedure, JSON-able
    driver: str  # "sim" | "hardware" | "fake"
    seed: Optional[int]  # scenario seed (sim), None on hardware
    cell_time_s: float  # cell clock when the result was obtained
    utc: str = field(default_factory=utc_now)
    software: dict = field(default_factory=dict)

    def to_json(self) -> dict:
        return {"procedure": self.procedure, "parameters": self.parameters, "driver": self.driver,
                "seed": self.seed, "cell_time_s": self.cell_time_s, "utc": self.utc, "software": self.software}


@dataclass
class TaughtTarget:
    """``T_R_h``: the one human input."""

    T_R_h: np.ndarray
    obtained: Obtained


@dataclass
class GridPoint:
    """One pose of the Eq. (1) grid: the offset in F_h and the settled wrench there."""

    dx_m: float
    dy_m: float
    dgamma_rad: float
    value: float  # |f| + |tau| (N + N·m, as in Eq. (1))
    force_n: list  # settled force in F_G, 3 values
    torque_nm: list  # settled torque in F_G, 3 values
    settled: bool = True  # False: the wrench had not settled at the timeout (window mean recorded)
    stage: str = "paper grid"  # which grid of the procedure measured it ("paper grid" | "fine grid")
    blocked: bool = False  # True: the move there was stopped on a force; the wrench is the stop wrench

    def to_json(self) -> dict:
        return {"dx_m": self.dx_m, "dy_m": self.dy_m, "dgamma_rad": self.dgamma_rad, "value": self.value,
                "force_n": list(self.force_n), "torque_nm": list(self.torque_nm), "settled": self.settled,
                "stage": self.stage, "blocked": self.blocked}


@dataclass
class RefinedTarget:
    """``T~_R_h`` of Eq. (1), the z-aligned pose the grid was laid around, and the whole grid."""

    T_R_h: np.ndarray
    T_R_h_aligned: np.ndarray
    grid: list  # of GridPoint, in the order measured
    best_index: int
    obtained: Obtained


@dataclass
class ZminStep:
    height_m: float  # total upward distance from the refined pose at this step
    f_x_n: float  # settled f_x in F_G after moving by dx
    settled: bool = True  # False: not settled at the timeout (window mean recorded)
    side: str = "+x"  # which push this f_x followed


@dataclass
class Zmin:
    z_min_m: float
    steps: list  # of ZminStep
    obtained: Obtained


@dataclass
class CellState:
    cell: str
    taught: Optional[TaughtTarget] = None
    refined: Optional[RefinedTarget] = None
    z_min: Optional[Zmin] = None

    # --- updates (each clears what was derived from the result it replaces) ---------------------
    def set_taught(self, T_R_h: np.ndarray, obtained: Obtained) -> None:
        self.taught = TaughtTarget(frames.check_pose(T_R_h, "T_R_h").copy(), obtained)
        self.refined = None
        self.z_min = None

    def set_refined(self, T_R_h: np.ndarray, T_R_h_aligned: np.ndarray, grid: list, best_index: int,
                    obtained: Obtained) -> None:
        pts = [g if isinstance(g, GridPoint) else _grid_point(g, f"grid[{i}]") for i, g in enumerate(grid)]
        if not (0 <= best_index < len(pts)):
            raise ValueError(f"best_index {best_index} outside the grid of {len(pts)} points")
        self.refined = RefinedTarget(frames.check_pose(T_R_h, "T_R_h_refined").copy(),
                                     frames.check_pose(T_R_h_aligned, "T_R_h_aligned").copy(), pts,
                                     int(best_index), obtained)
        self.z_min = None

    def set_z_min(self, z_min_m: float, steps: list, obtained: Obtained) -> None:
        if not (math.isfinite(z_min_m) and z_min_m > 0):
            raise ValueError(f"z_min must be a positive number of m, got {z_min_m!r}")
        st = [s if isinstance(s, ZminStep) else ZminStep(float(s["height_m"]), float(s["f_x_n"]),
                                                         bool(s.get("settled", True)), str(s.get("side", "+x")))
              for s in steps]
        self.z_min = Zmin(float(z_min_m), st, obtained)

    # --- JSON ---------------------------------------------------------------------------------------
    def to_json(self) -> dict:
        out: dict = {"format": FORMAT, "format_version": FORMAT_VERSION, "cell": self.cell,
                     "units": "SI (m, rad, N, N·m, s); poses are 4x4 T_R_G in F_R, row-major"}
        if self.taught is not None:
            out["T_R_h"] = {"T": _pose_json(self.taught.T_R_h), "frame": "F_R",
                            "obtained": self.taught.obtained.to_json()}
        if self.refined is not None:
            r = self.refined
            out["T_R_h_refined"] = {
                "T": _pose_json(r.T_R_h), "frame": "F_R", "T_R_h_aligned": _pose_json(r.T_R_h_aligned),
                "best_index": r.best_index,
                "grid_frame": "offsets (dx, dy, dgamma about z) in F_h of T_R_h_aligned; wrench in F_G",
                "grid": [g.to_json() for g in r.grid], "obtained": r.obtained.to_json()}
        if self.z_min is not None:
            z = self.z_min
            out["z_min"] = {"z_min_m": z.z_min_m, "frame": "-z of F_G from T_R_h_refined",
                            "steps": [{"height_m": s.height_m, "side": s.side, "f_x_n": s.f_x_n,
                                       "settled": s.settled} for s in z.steps],
                            "obtained": z.obtained.to_json()}
        return out

    @staticmethod
    def from_json(d: Any, where: str = "cell state") -> "CellState":
        _need_type(d, dict, where, "the top level")
        fmt = _field(d, "format", where)
        if fmt != FORMAT:
            raise CellStateError(f"{where}: field 'format': expected {FORMAT!r}, got {fmt!r}")
        ver = _field(d, "format_version", where)
        if ver != FORMAT_VERSION:
            raise CellStateError(f"{where}: field 'format_version': this reader knows {FORMAT_VERSION}, got {ver!r}")
        cell = _field(d, "cell", where)
        _need_type(cell, str, where, "cell")
        st = CellState(cell=cell)
        if "T_R_h" in d:
            e = d["T_R_h"]
            _need_type(e, dict, where, "T_R_h")
            st.taught = TaughtTarget(_pose(e, "T", where, "T_R_h.T"), _obtained(e, where, "T_R_h.obtained"))
        if "T_R_h_refined" in d:
            e, p = d["T_R_h_refined"], "T_R_h_refined"
            _need_type(e, dict, where, p)
            grid = _field(e, "grid", where, p)
            _need_type(grid, list, where, f"{p}.grid")
            if not grid:
                raise CellStateError(f"{where}: field '{p}.grid': empty")
            pts = []
            for i, g in enumerate(grid):
                try:
                    pts.append(_grid_point(g, f"{p}.grid[{i}]"))
                except CellStateError as err:
                    raise CellStateError(f"{where}: {err}") from None
            best = _field(e, "best_index", where, p)
            if not isinstance(best, int) or isinstance(best, bool) or not (0 <= best < len(pts)):
                raise CellStateError(f"{where}: field '{p}.best_index': expected an index into the grid of "
                                     f"{len(pts)} points, got {best!r}")
            st.refined = RefinedTarget(_pose(e, "T", where, f"{p}.T"), _pose(e, "T_R_h_aligned", where,
                                                                           f"{p}.T_R_h_aligned"),
                                       pts, best, _obtained(e, where, f"{p}.obtained"))
        if "z_min" in d:
            e, p = d["z_min"], "z_min"
            _need_type(e, dict, where, p)
            z = _number(_field(e, "z_min_m", where, p), where, f"{p}.z_min_m")
            if z <= 0:
                raise CellStateError(f"{where}: field '{p}.z_min_m': expected a positive height, got {z!r}")
            steps = _field(e, "steps", where, p)
            _need_type(steps, list, where, f"{p}.steps")
            out = []
            for i, s in enumerate(steps):
                q = f"{p}.steps[{i}]"
                _need_type(s, dict, where, q)
                settled = s.get("settled", True)
                if not isinstance(settled, bool):
                    raise CellStateError(f"{where}: field '{q}.settled': expected true or false, got {settled!r}")
                side = s.get("side", "+x")
                if not isinstance(side, str):
                    raise CellStateError(f"{where}: field '{q}.side': expected a string, got {side!r}")
                out.append(ZminStep(_number(_field(s, "height_m", where, q), where, f"{q}.height_m"),
                                    _number(_field(s, "f_x_n", where, q), where, f"{q}.f_x_n"), settled, side))
            st.z_min = Zmin(z, out, _obtained(e, where, f"{p}.obtained"))
        return st


# --- files ---------------------------------------------------------------------------------------------
def write_json_atomic(path: os.PathLike | str, obj) -> Path:
    """Write ``obj`` as JSON to ``path`` atomically (temp file in the same folder, fsync, os.replace), so a
    kill at any moment leaves the old file or the new one, never a torn one."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    text = json.dumps(obj, indent=1, allow_nan=False)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text + "\n")
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    try:  # make the rename itself durable
        dfd = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)
    except OSError:
        pass
    return path


def save_state(state: CellState, path: os.PathLike | str) -> Path:
    """Write ``state`` to ``path`` atomically (see :func:`write_json_atomic`)."""
    return write_json_atomic(path, state.to_json())


def load_state(path: os.PathLike | str) -> CellState:
    """Read and validate the state file at ``path``; CellStateError names the file and the bad field."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise CellStateError(f"{path}: no cell state file (run trees/teach.py first)") from None
    except OSError as e:
        raise CellStateError(f"{path}: cannot read ({e})") from None
    try:
        d = json.loads(text)
    except json.JSONDecodeError as e:
        raise CellStateError(f"{path}: not valid JSON ({e})") from None
    return CellState.from_json(d, str(path))


def load_or_new(path: os.PathLike | str, cell_name: str) -> CellState:
    """The state at ``path`` if the file exists (validated), else an empty state for ``cell_name``."""
    path = Path(path)
    if not path.exists():
        return CellState(cell=cell_name)
    st = load_state(path)
    if st.cell != cell_name:
        raise CellStateError(f"{path}: field 'cell': the file belongs to cell {st.cell!r}, not {cell_name!r}")
    return st


# --- validation helpers --------------------------------------------------------------------------------
def _field(d: dict, name: str, where: str, parent: str = "") -> Any:
    full = f"{parent}.{name}" if parent else name
    if name not in d:
        raise CellStateError(f"{where}: field '{full}' is missing")
    return d[name]


def _need_type(v: Any, t: type, where: str, full: str) -> None:
    if not isinstance(v, t) or (t is not bool and isinstance(v, bool)):
        raise CellStateError(f"{where}: field '{full}': expected {t.__name__}, got {type(v).__name__}")


def _number(v: Any, where: str, full: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise CellStateError(f"{where}: field '{full}': expected a finite number, got {v!r}")
    return float(v)


def _pose_json(T: np.ndarray) -> list:
    return [[float(v) for v in row] for row in np.asarray(T, dtype=float)]


def _pose(d: dict, name: str, where: str, full: str) -> np.ndarray:
    if name not in d:
        raise CellStateError(f"{where}: field '{full}' is missing")
    raw = d[name]
    try:
        a = np.asarray(raw, dtype=float)
    except (TypeError, ValueError):
        raise CellStateError(f"{where}: field '{full}': expected a 4x4 list of numbers") from None
    try:
        return frames.check_pose(a, full)
    except ValueError as e:
        raise CellStateError(f"{where}: field '{full}': {e}") from None


def _obtained(d: dict, where: str, full: str) -> Obtained:
    o = _field(d, "obtained", where)
    _need_type(o, dict, where, full)
    proc = _field(o, "procedure", where, full)
    _need_type(proc, str, where, f"{full}.procedure")
    par = _field(o, "parameters", where, full)
    _need_type(par, dict, where, f"{full}.parameters")
    drv = _field(o, "driver", where, full)
    _need_type(drv, str, where, f"{full}.driver")
    seed = _field(o, "seed", where, full)
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int)):
        raise CellStateError(f"{where}: field '{full}.seed': expected an integer or null, got {seed!r}")
    t = _number(_field(o, "cell_time_s", where, full), where, f"{full}.cell_time_s")
    utc = _field(o, "utc", where, full)
    _need_type(utc, str, where, f"{full}.utc")
    try:
        _dt.datetime.fromisoformat(utc)
    except ValueError:
        raise CellStateError(f"{where}: field '{full}.utc': not an ISO 8601 timestamp: {utc!r}") from None
    sw = o.get("software", {})
    _need_type(sw, dict, where, f"{full}.software")
    return Obtained(proc, par, drv, seed, t, utc, sw)


def _grid_point(g: Any, full: str) -> GridPoint:
    if not isinstance(g, dict):
        raise CellStateError(f"field '{full}': expected dict, got {type(g).__name__}")
    vals = {}
    for k in ("dx_m", "dy_m", "dgamma_rad", "value"):
        if k not in g:
            raise CellStateError(f"field '{full}.{k}' is missing")
        v = g[k]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise CellStateError(f"field '{full}.{k}': expected a finite number, got {v!r}")
        vals[k] = float(v)
    vec = {}
    for k in ("force_n", "torque_nm"):
        if k not in g:
            raise CellStateError(f"field '{full}.{k}' is missing")
        v = g[k]
        ok = isinstance(v, (list, tuple, np.ndarray)) and len(v) == 3 and all(
            isinstance(c, (int, float, np.floating)) and not isinstance(c, bool) and math.isfinite(c) for c in v)
        if not ok:
            raise CellStateError(f"field '{full}.{k}': expected 3 finite numbers, got {v!r}")
        vec[k] = [float(c) for c in v]
    settled = g.get("settled", True)
    if not isinstance(settled, bool):
        raise CellStateError(f"field '{full}.settled': expected true or false, got {settled!r}")
    stage = g.get("stage", "paper grid")
    if not isinstance(stage, str):
        raise CellStateError(f"field '{full}.stage': expected a string, got {stage!r}")
    blocked = g.get("blocked", False)
    if not isinstance(blocked, bool):
        raise CellStateError(f"field '{full}.blocked': expected true or false, got {blocked!r}")
    return GridPoint(vals["dx_m"], vals["dy_m"], vals["dgamma_rad"], vals["value"], vec["force_n"], vec["torque_nm"],
                     settled, stage, blocked)


# --- provenance, the sim's teach grasp, and the calibration a procedure takes from the state ----------------
#: The procedures that write the three results (``Obtained.procedure``).
TEACH_PROCEDURE = "trees/teach.py"
REFINE_PROCEDURE = "trees/refine_target.py"
ZMIN_PROCEDURE = "trees/find_zmin.py"

#: The simulated cell's grasp (x_m, z_m, beta_rad, relative to its reference grasp) at which the sim
#: calibration and the collections teach: the reference grasp, fingertips at the housing's bottom edge, where
#: the paper's grasp z range ([-8, -2] mm, up the housing) starts. Grasps sampled from a target taught at the
#: sim scenario's default grasp (z = -5 mm) would reach below the housing's top edge.
SIM_TEACH_GRASP = (0.0, 0.0, 0.0)


def obtained_now(procedure: str, parameters: Any, *, driver: str, seed: Optional[int],
                 cell_time_s: float) -> Obtained:
    """The provenance of a result obtained now: ``parameters`` as JSON, the seed on the sim only, the
    software versions."""
    from recordings.jsonio import jsonable
    from recordings.versions import software_versions

    return Obtained(procedure=procedure, parameters=jsonable(parameters), driver=driver,
                    seed=seed if driver == "sim" else None, cell_time_s=float(cell_time_s),
                    software=software_versions())


def scenario_default_grasp() -> tuple:
    """The sim scenario's default grasp (x_m, z_m, beta_rad): where trees/teach.py teaches on a default sim cell."""
    from drivers.sim.scenario import Scenario

    return tuple(float(v) for v in Scenario().initial_grasp)


def teach_grasp_of(state: CellState) -> tuple:
    """The sim grasp the state's T_R_h was taught at: ``sim_initial_grasp`` in the teach's recorded parameters
    (the sim calibration and collect_insert's in-tree calibration record it), else the scenario's default
    grasp (trees/teach.py records none)."""
    par = state.taught.obtained.parameters if state.taught is not None else {}
    g = par.get("sim_initial_grasp") if isinstance(par, dict) else None
    if g is not None and len(g) == 3:
        return tuple(float(v) for v in g)
    return scenario_default_grasp()


@dataclass
class Calibration:
    """What a procedure needs from the calibration: taught T_R_h, refined T~_R_h (F_R), z_min (m)."""

    T_R_h: np.ndarray
    T_R_h_refined: np.ndarray
    z_min_m: float
    source: str = "state"

    def to_json(self) -> dict:
        return {"T_R_h": np.asarray(self.T_R_h, float).tolist(),
                "T_R_h_refined": np.asarray(self.T_R_h_refined, float).tolist(),
                "z_min_m": float(self.z_min_m), "source": self.source,
                "frames": "T_R_h, T_R_h_refined: F_R <- F_h (gripper pose with the part seated, row-major "
                          "4x4, m); z_min_m: find_zmin's minimum unplug height along -z of F_G from "
                          "T_R_h_refined (m); T_unplug adds parameters.unplug_margin_m"}

    @staticmethod
    def from_json(d: dict) -> "Calibration":
        return Calibration(np.asarray(d["T_R_h"], float), np.asarray(d["T_R_h_refined"], float),
                           float(d["z_min_m"]), str(d.get("source", "stored")))


def calibration_from_state(state: CellState, *, driver: str, seed: Optional[int] = None,
                           sim_initial_grasp: Optional[tuple] = None) -> Calibration:
    """The calibration of a ``CellState``, or ValueError saying what is missing or does not fit this run
    (another driver; on the sim, a target taught at another grasp than the one the part is held at now). A
    sim state from another seed is accepted: the receptacle is the scenario's, the same for every seed (only
    the simulated operator's error and the sensor noise differ)."""
    missing = [n for n, v in (("taught T_R_h (trees/teach.py)", state.taught),
                              ("refined T~_R_h (trees/refine_target.py)", state.refined),
                              ("z_min (trees/find_zmin.py)", state.z_min)) if v is None]
    if missing:
        raise ValueError("the cell state file lacks " + ", ".join(missing))
    for name, entry in (("T_R_h", state.taught), ("T~_R_h", state.refined), ("z_min", state.z_min)):
        o = entry.obtained
        if o.driver != driver:
            raise ValueError(f"{name} was obtained with --driver {o.driver}, not {driver}")
    if driver == "sim" and sim_initial_grasp is not None:
        taught_at = teach_grasp_of(state)
        if not np.allclose(taught_at, sim_initial_grasp, atol=1e-9):
            raise ValueError(f"T_R_h was taught at the sim grasp {taught_at}, but this run holds the part at "
                             f"{tuple(sim_initial_grasp)}: pass --sim-initial-grasp {' '.join(map(repr, taught_at))}")
    return Calibration(state.taught.T_R_h, state.refined.T_R_h, float(state.z_min.z_min_m), "state")
