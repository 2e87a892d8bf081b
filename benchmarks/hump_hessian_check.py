"""How exact the Newton stage's second derivatives are, constraint by constraint.

The interior-point stage (:func:`glideslope_jax.newton_times`) differentiates the
firing-time constraints (:func:`glideslope_jax.time_constraints`) twice with JAX. This compares, on the
paper's approach case 3 (its best log mapping, N = 6), each constraint's Hessian from JAX
(forward over reverse) with central differences of its JAX Jacobian (forward mode), relative
to that Hessian's largest entry. The fuel, the impulses, the gaps and the firing-point angles
agree to the differences' own accuracy; the field-of-view humps do not: a hump is evaluated at
a fixed time on its arc, exact in value and first derivatives (the envelope theorem), and its
second derivatives miss the hump's motion along the arc.

Run: ``python benchmarks/hump_hessian_check.py`` (under a minute). Prints a table; writes
nothing.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

jax.config.update("jax_enable_x64", True)

import glideslope_jax as gs  # noqa: E402


def main(N=6, h=1e-6):
    scn = gs.paper_approach()
    T = scn.duration
    table = gs.plan_table(scn, gs.scenario_beta(scn), T)
    x = jnp.asarray(np.asarray(gs.logmap_times(T, N, 8.6, 1.3))[1:-1] / float(T))

    def values(y):
        t = jnp.concatenate([jnp.zeros(1), y * T, T[None]])
        f, c = gs.time_constraints(scn, t, table, gs.FOV_SAMPLES)
        return jnp.concatenate([f[None], *c])

    jac = jax.jit(jax.jacfwd(values))
    hess = np.asarray(jax.jit(jax.jacfwd(jax.jacrev(values)))(x))
    fd = np.stack([(np.asarray(jac(x.at[j].add(h))) - np.asarray(jac(x.at[j].add(-h)))) / (2 * h)
                   for j in range(x.size)], -1)  # fmt: skip
    names = (["fuel"] + [f"FOV hump {k // 2 + 1}{'ab'[k % 2]}" for k in range(2 * (N - 1))]
             + [f"FOV at t{m}" for m in range(1, N - 1)] + [f"gap {m + 1}" for m in range(N - 1)]
             + [f"impulse {m + 1}" for m in range(N)])  # fmt: skip
    print(f"{'constraint':<16}{'largest |H|, JAX':>18}{'largest, differences':>22}{'|H - differences| / largest':>30}")
    for name, H, D in zip(names, hess, fd):
        scale = np.abs(H).max()
        err = np.abs(H - D).max() / scale if scale > 0 else 0.0
        print(f"{name:<16}{scale:>18.4g}{np.abs(D).max():>22.4g}{err:>30.2e}")


if __name__ == "__main__":
    main()
