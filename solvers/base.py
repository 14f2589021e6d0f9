"""What crosses the boundary between the NMPC and a solver backend."""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from swmrctl.ocp import OCP


@dataclass
class Solution:
    """A backend's answer for one control step."""

    w: np.ndarray  # new primal iterate (states and inputs of the OCP)
    slack: np.ndarray  # sigma of every softened constraint (0 where satisfied)
    ok: bool  # False: do not use w (the tracker falls back)
    status: str  # the backend's own words, for logs
    # Phase "linearise": the backend's evaluations of the OCP at w_guess for p, its QP data (the Gauss-Newton
    # linearisation; an SQP's of every iteration, with its convergence test). It needs this step's measurement
    # chi_k, node 0 of w_guess and the start of Algorithm 1 behind p's references, so it runs after the
    # measurement arrives (there is no RTI preparation ahead of it). 0 where the evaluations are interleaved with
    # the solver's iterations (IPOPT: all in solve_ms).
    linearise_ms: float
    solve_ms: float  # phase "solve": the QP or NLP solve itself
    iterations: int = 1


class Backend(ABC):
    """A way of solving the one OCP. Subclasses never re-derive model, costs or constraints."""

    name: str = ""
    kind: str = ""  # "RTI", "SQP" or "NLP"

    def __init__(self, ocp: OCP):
        self.ocp = ocp

    @abstractmethod
    def solve(self, w_guess: np.ndarray, p: np.ndarray) -> Solution:
        """Improve w_guess (already shifted, with node 0 set to the measured state) for parameters p."""

    def reset(self) -> None:
        """Forget what earlier solves left (a solver object, a warm start): a new Moving phase, maybe of another
        run on the same controller (a sweep's worker, serve), must not depend on the runs before it."""
