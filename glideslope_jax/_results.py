"""Integer result codes. Each member carries its message, so a batch row can say why it failed."""

from __future__ import annotations

import enum

import jax.numpy as jnp


class RESULTS(enum.IntEnum):
    """Outcome of a solve or of one row of a batch.

    The integer value travels inside jitted and vmapped code (``Plan.result``); ``RESULTS(code)``
    turns it back into a member with a ``message``. When several failures apply to one row,
    :func:`code_from_flags` reports the one nearest the input.
    """

    ok = 0
    unreachable_duration = 1
    infeasible_constraints = 2
    invalid_input = 3
    singular_arc = 4
    not_converged = 5

    @property
    def message(self) -> str:
        return _MESSAGES[self]


_MESSAGES = {
    RESULTS.ok: "a plan that meets every constraint",
    RESULTS.unreachable_duration: (
        "the transfer time cannot be reached by the exponential profile "
        "(approach needs T > rho_T / rhodot_0; departure needs 0 < T < rho_T / rhodot_0)"
    ),
    RESULTS.infeasible_constraints: "no plan found that meets the field-of-view, gap and impulse constraints",
    RESULTS.invalid_input: "invalid input (non-finite numbers, r0 = rT, non-positive range rates, bad times)",
    RESULTS.singular_arc: (
        "an arc's targeting matrix is singular (a gap near a whole orbital period, "
        "or near half a period with out-of-plane motion)"
    ),
    RESULTS.not_converged: "the Newton solve for beta or the optimiser did not converge",
}


def code_from_flags(*, invalid, unreachable, singular, not_converged, infeasible):
    """Traceable: the result code for a row from its failure flags (bool arrays, broadcast).

    The cause nearest the input wins, so a NaN row says ``invalid_input`` rather than
    ``singular_arc``.
    """
    code = jnp.where(infeasible, RESULTS.infeasible_constraints, RESULTS.ok)
    code = jnp.where(not_converged, RESULTS.not_converged, code)
    code = jnp.where(singular, RESULTS.singular_arc, code)
    code = jnp.where(unreachable, RESULTS.unreachable_duration, code)
    return jnp.where(invalid, RESULTS.invalid_input, code).astype(jnp.int32)


def status_name(code) -> str:
    """Name of a result code (``'ok'``, ``'singular_arc'``, ...)."""
    return RESULTS(int(code)).name


class GlideslopeError(ValueError):
    """Raised by entry points called with ``throw=True`` when the result is not ``ok``."""
