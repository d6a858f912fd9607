"""The verdict on a rotation sequence: optimal as the seed paper defines it, and the user's --require.

One numbering everywhere, rins-model.md section 7's: 1 attitude, 2 dwell, 3 velocity,
4 position. A sequence is **optimal** when it is feasible and closed (else it is bad input,
a UsageError, exit 2, and never reaches a verdict), (1) the sum of its motions' attitude
errors vanishes for every error term the gimbal excites and (2) the total dwell is equal at
A, B, C and D. (3) velocity and (4) position are the order-dependent refinement the paper
leaves open: always reported and graded (per term and as the norm, per period), never part
of "optimal"; they become pass/fail only when the user asks, ``--require
velocity=MM_S_PER_PERIOD`` or ``--require position=M_PER_PERIOD`` (the norm), or
``velocity:TERM=...`` (one term's horizontal residual).

Verdict words and exit statuses: ``optimal`` (0); ``not optimal`` (1), naming each failed
condition and term; ``optimal, requirement not met`` (1), naming the requirement exceeded.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from host_tools.exceptions import UsageError
from host_tools.sequences.conditions import ALL_TERMS, Validation
from host_tools.sequences.motion_errors import TERMS

#: The conditions of rins-model.md section 7, by number.
CONDITIONS = {1: "attitude", 2: "dwell", 3: "velocity", 4: "position"}
_NUMBER = {name: number for number, name in CONDITIONS.items()}
#: The graded quantities, their display unit and the factor from SI to it.
GRADED_UNITS = {"velocity": ("mm/s per period", 1e3), "position": ("m per period", 1.0)}
OPTIMAL_MEANING = "feasible, closed, attitude error of every excited term cancelled, equal dwell at A, B, C, D"
REQUIRE_HELP = ("KEY=LIMIT: fail (exit 1) when a graded residual exceeds LIMIT: velocity=MM_S_PER_PERIOD, "
                "position=M_PER_PERIOD (the norm), or velocity:TERM=... / position:TERM=... (one term, "
                "e.g. velocity:m_zx=50); repeatable")


@dataclass(frozen=True)
class Requirement:
    """``--require KEY=LIMIT``: the norm (term None) or one term's residual must not exceed limit."""

    quantity: str          # "velocity" or "position"
    limit: float           # in GRADED_UNITS[quantity]
    term: str | None = None

    @property
    def key(self) -> str:
        return self.quantity if self.term is None else f"{self.quantity}:{self.term}"

    @property
    def unit(self) -> str:
        return GRADED_UNITS[self.quantity][0]

    def __str__(self) -> str:
        return f"--require {self.key}={self.limit:g}"


def parse_requirement(text: str) -> Requirement:
    """Parse ``velocity=250``, ``position=40`` or ``velocity:m_zx=5``; UsageError naming the fault."""
    example = "e.g. velocity=250 (mm/s per period) or position=40 (m per period)"
    key, sep, value = text.partition("=")
    if not sep:
        raise UsageError(f"--require {text!r}: expected KEY=LIMIT, {example}")
    quantity, _, term = key.strip().partition(":")
    if quantity not in GRADED_UNITS:
        raise UsageError(f"--require {text!r}: unknown key {quantity!r}: choose velocity or position "
                         "(optionally velocity:TERM or position:TERM)")
    if term and term not in ALL_TERMS:
        raise UsageError(f"--require {text!r}: unknown term {term!r}: the terms are {', '.join(ALL_TERMS)}")
    if ":" in key and not term:
        raise UsageError(f"--require {text!r}: no term after ':' (e.g. {quantity}:m_zx=5)")
    try:
        limit = float(value)
    except ValueError:
        raise UsageError(f"--require {text!r}: the limit {value!r} is not a number ({example})") from None
    if not (math.isfinite(limit) and limit > 0.0):
        raise UsageError(f"--require {text!r}: the limit must be a positive number "
                         f"({GRADED_UNITS[quantity][0]}), got {value.strip()}")
    return Requirement(quantity, limit, term or None)


def check_requirements(requirements) -> tuple[Requirement, ...]:
    """The requirements as a tuple, refusing one key given twice (UsageError)."""
    requirements, seen = tuple(requirements), set()
    for requirement in requirements:
        if requirement.key in seen:
            raise UsageError(f"--require {requirement.key} is given twice")
        seen.add(requirement.key)
    return requirements


def residual_scaled(quantity: str, dv_mps: np.ndarray, dp_m: np.ndarray, values: np.ndarray) -> np.ndarray:
    """(..., 24, 2) the per-term horizontal residual of ``quantity`` at the term values, display unit."""
    per_unit = dv_mps if quantity == "velocity" else dp_m
    return per_unit * values[:, None] * GRADED_UNITS[quantity][1]


def measure(requirement: Requirement, scaled: np.ndarray) -> np.ndarray:
    """(...) the value a requirement bounds, from (..., 24, 2) residual_scaled: RSS or one term's |.|."""
    if requirement.term is None:
        return np.sqrt(np.sum(scaled**2, axis=(-2, -1)))
    return np.hypot(*np.moveaxis(scaled[..., ALL_TERMS.index(requirement.term), :], -1, 0))


@dataclass(frozen=True)
class Failure:
    """A failed condition (1-4), in words, and the terms it names."""

    number: int
    detail: str
    terms: tuple[str, ...] = ()

    @property
    def condition(self) -> str:
        return CONDITIONS[self.number]

    def __str__(self) -> str:
        return f"{self.number} {self.condition}: {self.detail}"


@dataclass(frozen=True)
class RequirementResult:
    requirement: Requirement
    value: float

    @property
    def met(self) -> bool:
        return self.value <= self.requirement.limit


@dataclass(frozen=True)
class Verdict:
    """``optimal`` (the paper's sense), the failed conditions, the --require results."""

    optimal: bool
    failures: tuple[Failure, ...]
    requirements: tuple[RequirementResult, ...]

    @property
    def passed(self) -> bool:
        return not self.failures

    @property
    def word(self) -> str:
        if self.passed:
            return "optimal"
        return "optimal, requirement not met" if self.optimal else "not optimal"

    @property
    def exit_status(self) -> int:
        return 0 if self.passed else 1

    @property
    def line(self) -> str:
        """The one verdict line every command prints (validate, design's rows, the demo summary)."""
        if self.passed:
            met = "; ".join(f"{r.requirement} met ({r.value:.4g} {r.requirement.unit})" for r in self.requirements)
            return f"verdict: optimal ({OPTIMAL_MEANING})" + (f"; {met}" if met else "")
        return f"verdict: {self.word}: " + "; ".join(str(f) for f in self.failures)

    def as_json(self) -> dict:
        return {
            "verdict": self.word, "optimal": self.optimal, "exit_status": self.exit_status,
            "optimal_means": OPTIMAL_MEANING,
            "failed": [{"number": f.number, "condition": f.condition, "detail": f.detail, "terms": list(f.terms)}
                       for f in self.failures],
            "requirements": [{"key": r.requirement.key, "limit": r.requirement.limit, "unit": r.requirement.unit,
                              "value": r.value, "met": r.met} for r in self.requirements],
        }


def judge(result: Validation, values: np.ndarray, requirements=()) -> Verdict:
    """The verdict on a validated sequence with the terms at ``values`` (24,)."""
    failures = []
    residual = [term for term, ok in zip(TERMS, result.attitude_ok) if not ok]
    if residual:
        failures.append(Failure(1, f"not cancelled for {', '.join(residual)}", tuple(residual)))
    if not result.dwell_ok:
        times = ", ".join(f"{a} {t:g} s" for a, t in result.dwell_time_s.items())
        failures.append(Failure(2, f"unequal ({times})"))
    optimal = not failures
    results = []
    for requirement in requirements:
        scaled = residual_scaled(requirement.quantity, result.dv_mps, result.dp_m, values)
        outcome = RequirementResult(requirement, float(measure(requirement, scaled)))
        results.append(outcome)
        if not outcome.met:
            failures.append(Failure(_NUMBER[requirement.quantity],
                                    f"{outcome.value:.4g} {requirement.unit} exceeds {requirement}",
                                    (requirement.term,) if requirement.term else ()))
    return Verdict(optimal, tuple(failures), tuple(results))


def largest_term(scaled: np.ndarray) -> tuple[str, float]:
    """The term with the largest horizontal residual in (24, 2) residual_scaled, and that residual."""
    magnitude = np.hypot(scaled[:, 0], scaled[:, 1])
    t = int(np.argmax(magnitude))
    return ALL_TERMS[t], float(magnitude[t])


def graded_line(result: Validation, values: np.ndarray) -> str:
    """One line: conditions 3 and 4 graded, the norm over the 24 terms and the largest term, per period."""
    parts = []
    for quantity in GRADED_UNITS:
        scaled = residual_scaled(quantity, result.dv_mps, result.dp_m, values)
        unit = GRADED_UNITS[quantity][0].split()[0]
        name, largest = largest_term(scaled)
        norm = float(np.sqrt(np.sum(scaled**2)))
        parts.append(f"{_NUMBER[quantity]} {quantity} {norm:.4g} {unit} (largest {name} {largest:.3g})")
    return f"graded, per {result.period_s:g} s period (RSS over the 24 terms at their sizes): " + ", ".join(parts)
