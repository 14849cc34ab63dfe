"""The system scenario of the paper, Section II, with the defaults of Section IV.

Symbols (paper -> field):

==========  ========================  ================================================
paper       field                     unit and meaning
==========  ========================  ================================================
T           ``T``                     s, flight period
delta_t     ``dt``                    s, slot length (N = T / dt slots)
H           ``H``                     m, flight altitude
V_max       ``v_max``                 m/s, maximum speed
P_max       ``p_max_dbm``             dBm, peak power (``p_max`` in W)
P_bar       ``p_avg_dbm``             dBm, average power (``p_avg`` in W)
xi_0        ``xi0_db``                dB re 1/W (``xi0`` linear, per W)
L           ``L``                     channel uses, blocklength (inf allowed)
varepsilon  ``eps_bob``               decoding error probability at Bob
epsilon     ``eps_eve``               information leakage at Eve
w_b, w_e    ``bob``, ``eve``          m, horizontal positions (x, y) on the ground
q_I, q_F    ``q_start``, ``q_end``    m, horizontal start and end positions (x, y)
==========  ========================  ================================================

The SNR convention is ``gamma = xi0 * P / d**2`` with ``P`` in W and ``d`` in m,
eq. (5); ``xi0_db = 60`` means ``xi0 = 1e6`` per W.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass
from numbers import Real

__all__ = ["Scenario", "InfeasibleScenarioError", "EPS_MAX", "FIELD_UNITS", "L_MIN", "P_MAX_DBM_RANGE",
           "XI0_DB_RANGE"]

_N_TOL = 1e-9
#: eps_bob and eps_eve lie in (0, EPS_MAX). Eq. (4) is the normal approximation for small
#: error probabilities; with eps < 1/2, Q^-1(eps) > 0, so the dispersion terms only
#: subtract, which :mod:`nlpsec.relax` relies on.
EPS_MAX = 0.5
#: p_max_dbm lies in this range [dBm] (1 µW to 1 kW): every UAV transmitter, with room.
P_MAX_DBM_RANGE = (-30.0, 60.0)
#: xi0_db lies in this range [dB re 1/W]: the reference channel gain at 1 m over the noise
#: power, tens of dB for any radio link (the paper's 60 dB, the sampler's 50 to 70 dB).
XI0_DB_RANGE = (0.0, 150.0)
#: L is at least this [channel uses], or math.inf: a block of one channel use.
L_MIN = 1.0
#: Each field's unit, as the tables and messages print it.
FIELD_UNITS = {"T": "s", "dt": "s", "H": "m", "v_max": "m/s", "p_max_dbm": "dBm", "p_avg_dbm": "dBm",
               "xi0_db": "dB re 1/W", "L": "channel uses", "eps_bob": "", "eps_eve": "", "bob": "m", "eve": "m",
               "q_start": "m", "q_end": "m"}


class InfeasibleScenarioError(ValueError):
    """The start and end positions cannot be joined within the flight period."""


def _dbm_to_w(dbm: float) -> float:
    return 10.0 ** (dbm / 10.0) / 1000.0


def _check_real(name: str, value, *, allow_inf: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, Real):
        raise ValueError(f"{name} must be a real number, got {value!r} ({type(value).__name__})")
    value = float(value)
    if math.isnan(value) or (math.isinf(value) and not allow_inf):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return value


def _check_point(name: str, value) -> tuple[float, float]:
    try:
        items = tuple(value)
    except TypeError:
        raise ValueError(f"{name} must be a pair (x, y) of finite numbers in m, got {value!r}") from None
    if len(items) != 2:
        raise ValueError(f"{name} must be a pair (x, y) of finite numbers in m, got {value!r}")
    return (_check_real(f"{name}[0]", items[0]), _check_real(f"{name}[1]", items[1]))


@dataclass(frozen=True)
class Scenario:
    """One instance of problem (7): geometry, radio parameters and time grid.

    All fields are plain floats and tuples (no solver objects), so a scenario can be
    pickled to worker processes and written to JSON. Validation happens at
    construction; every error names the field and its allowed range.

    Parameters
    ----------
    T : float
        Flight period [s], > 0.
    dt : float
        Slot length [s], > 0; ``T / dt`` must be an integer ``N >= 2``.
    H : float
        Flight altitude [m], > 0.
    v_max : float
        Maximum UAV speed [m/s], > 0.
    p_max_dbm : float
        Peak transmit power P_max [dBm], in [-30, 60] (:data:`P_MAX_DBM_RANGE`).
    p_avg_dbm : float or None
        Average-power budget P_bar [dBm], in [-30, ``p_max_dbm``]; ``None`` means
        exactly P_max / 2 (the paper's choice).
    xi0_db : float
        Reference SNR xi_0 = zeta_0 / sigma^2 [dB re 1/W]: SNR = xi0 * P / d^2; in [0, 150]
        (:data:`XI0_DB_RANGE`).
    L : float
        Blocklength [channel uses], >= 1; ``math.inf`` drops the dispersion terms.
    eps_bob, eps_eve : float
        Decoding error probability at Bob and leakage at Eve, each in (0, 0.5): the
        normal approximation of eq. (4) is meant for small error probabilities.
    bob, eve : (float, float)
        Horizontal positions of Bob and Eve [m] (both on the ground).
    q_start, q_end : (float, float)
        Horizontal start and end positions of the UAV [m], flown at altitude H.
    """

    T: float = 60.0
    dt: float = 1.0
    H: float = 100.0
    v_max: float = 10.0
    p_max_dbm: float = 20.0
    p_avg_dbm: float | None = None
    xi0_db: float = 60.0
    L: float = 400.0
    eps_bob: float = 1e-5
    eps_eve: float = 1e-2
    bob: tuple[float, float] = (0.0, 0.0)
    eve: tuple[float, float] = (400.0, 0.0)
    q_start: tuple[float, float] = (200.0, 100.0)
    q_end: tuple[float, float] = (200.0, -100.0)

    def __post_init__(self) -> None:
        put = lambda name, value: object.__setattr__(self, name, value)  # noqa: E731
        for name in ("T", "dt", "H", "v_max"):
            value = _check_real(name, getattr(self, name))
            if value <= 0:
                raise ValueError(f"{name} must be > 0, got {value!r}")
            put(name, value)
        for name, (lo, hi) in (("p_max_dbm", P_MAX_DBM_RANGE), ("xi0_db", XI0_DB_RANGE)):
            value = _check_real(name, getattr(self, name))
            if not lo <= value <= hi:
                raise ValueError(f"{name} must be in [{lo:g}, {hi:g}] {FIELD_UNITS[name]}, got {value!r}")
            put(name, value)
        if self.p_avg_dbm is not None:
            p_avg_dbm = _check_real("p_avg_dbm", self.p_avg_dbm)
            if p_avg_dbm > self.p_max_dbm:
                raise ValueError(
                    f"p_avg_dbm must be <= p_max_dbm = {self.p_max_dbm} dBm, got {p_avg_dbm!r}"
                )
            if p_avg_dbm < P_MAX_DBM_RANGE[0]:
                raise ValueError(f"p_avg_dbm must be >= {P_MAX_DBM_RANGE[0]:g} dBm, got {p_avg_dbm!r}")
            put("p_avg_dbm", p_avg_dbm)
        L = _check_real("L", self.L, allow_inf=True)
        if not L >= L_MIN:
            raise ValueError(f"L must be >= {L_MIN:g} channel use (or math.inf), got {L!r}")
        put("L", L)
        for name in ("eps_bob", "eps_eve"):
            value = _check_real(name, getattr(self, name))
            if not 0.0 < value < EPS_MAX:
                raise ValueError(
                    f"{name} must be in the open interval (0, {EPS_MAX:g}), got {value!r}: the normal "
                    f"approximation of eq. (4) is meant for small error probabilities"
                )
            put(name, value)
        for name in ("bob", "eve", "q_start", "q_end"):
            put(name, _check_point(name, getattr(self, name)))

        ratio = self.T / self.dt
        n = round(ratio)
        if abs(ratio - n) > _N_TOL * max(1.0, ratio):
            raise ValueError(f"T / dt must be an integer number of slots, got T={self.T} s, dt={self.dt} s")
        if n < 2:
            raise ValueError(f"T / dt must be >= 2 slots (N >= 2), got N = {n}")
        gap = math.dist(self.q_start, self.q_end)
        reach = (n - 1) * self.v_max * self.dt
        if reach < gap * (1 - 1e-12):
            raise InfeasibleScenarioError(
                f"q_start and q_end are {gap:.6g} m apart but N-1 = {n - 1} moves of at most "
                f"v_max*dt = {self.v_max * self.dt:.6g} m reach only {reach:.6g} m: "
                f"increase T or v_max"
            )

    # ---- derived quantities -------------------------------------------------
    @property
    def N(self) -> int:
        """Number of slots, ``T / dt``; q[1] = q_start, q[N] = q_end."""
        return round(self.T / self.dt)

    @property
    def p_max(self) -> float:
        """Peak power P_max [W]."""
        return _dbm_to_w(self.p_max_dbm)

    @property
    def p_avg(self) -> float:
        """Average-power budget P_bar [W] (P_max / 2 when ``p_avg_dbm`` is None)."""
        return self.p_max / 2.0 if self.p_avg_dbm is None else _dbm_to_w(self.p_avg_dbm)

    @property
    def xi0(self) -> float:
        """Reference SNR xi_0 [1/W], linear."""
        return 10.0 ** (self.xi0_db / 10.0)

    @property
    def step(self) -> float:
        """Longest move per slot, v_max * dt [m]."""
        return self.v_max * self.dt

    # ---- construction and serialisation ------------------------------------
    @classmethod
    def paper(cls, **overrides) -> "Scenario":
        """The scenario of the paper's Section IV, with ``overrides`` applied."""
        return cls(**overrides)

    def replace(self, **changes) -> "Scenario":
        """A copy with ``changes`` applied (validated again)."""
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        """Plain-dict form; ``L = inf`` is written as the string ``"inf"`` (valid JSON)."""
        out = dataclasses.asdict(self)
        for key in ("bob", "eve", "q_start", "q_end"):
            out[key] = list(out[key])
        if math.isinf(out["L"]):
            out["L"] = "inf"
        return out

    @classmethod
    def from_dict(cls, data: dict) -> "Scenario":
        """Inverse of :meth:`to_dict`; unknown keys are an error."""
        data = dict(data)
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - names)
        if unknown:
            raise ValueError(f"unknown Scenario fields {unknown}; valid fields are {sorted(names)}")
        if isinstance(data.get("L"), str):
            if data["L"].strip().lower() not in ("inf", "infinity"):
                raise ValueError(f"L must be a number or 'inf', got {data['L']!r}")
            data["L"] = math.inf
        for key in ("bob", "eve", "q_start", "q_end"):
            if key in data and isinstance(data[key], list):
                data[key] = tuple(data[key])
        return cls(**data)

    def to_json(self) -> str:
        """:meth:`to_dict` as JSON text (the format of ``--scenario FILE.json``)."""
        return json.dumps(self.to_dict(), sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> "Scenario":
        """Inverse of :meth:`to_json`; unknown keys are an error."""
        return cls.from_dict(json.loads(text))
