"""The augmentation (Uzawa) loop of theory §7.3 on a fixed-point map given in closed form."""

from types import SimpleNamespace

import numpy as np
import pytest

from tribocell.solver import solve_step

LAM_STAR = np.array([1.0, 0.4, 0.0])  # MPa, the fixed point (a node out of contact last)


class _MapNewton:
    """Stands in for Newton: "solving" with multipliers λ̄ returns λ = G(λ̄).

    G first returns ``burst`` changes of growing size and alternating sign, whatever λ̄
    (a node switching state at every update, which drives ω to its floor), and from then
    on the linear contraction G(λ̄) = λ* + ρ (λ̄ − λ*)."""

    def __init__(self, rho, burst):
        self.rho, self.burst = rho, list(burst)
        self.model = SimpleNamespace(W=1.0, contact=SimpleNamespace(mu=0.5))
        self.timings = {}
        self.calls = 0

    def solve(self, q, U, p, cs, v_fixed=False):
        self.calls += 1
        lam_bar = cs.lam_bar
        if self.burst:
            lam = np.maximum(lam_bar + self.burst.pop(0), 0.0)
        else:
            lam = LAM_STAR + self.rho * (lam_bar - LAM_STAR)
        c = SimpleNamespace(lam=lam, t=np.zeros_like(lam), kappa=np.ones_like(lam))
        return SimpleNamespace(converged=True, q=q, iterations=1, residuals=[0.0], consistent=True,
                               ev=SimpleNamespace(contact=c))


def _state():
    return SimpleNamespace(lam_bar=LAM_STAR + np.array([-2e-3, 1e-3, 0.0]), t_bar=np.zeros(3))


@pytest.mark.parametrize("rho", [-0.3, 0.5])
def test_relaxation_recovers_once_the_stall_is_over(rho):
    """Four growing changes halve ω to 1/16. At that ω the relaxed iteration of a
    contraction with rate ρ contracts only by 1 − (1 − ρ)/16 per augmentation (0.92 for
    ρ = −0.3: the multiplier change stuck near 2·10⁻⁴ of the unilateral composite cell,
    docs/verification.md §6), too slow for 30 augmentations; ω must relax less again
    once the changes shrink, and the loop then ends at the fixed point."""
    burst = [1e-3 * (1.3 ** k) * (-1) ** k for k in range(5)]
    newton = _MapNewton(rho, burst)
    cs = _state()
    out = solve_step(newton, np.zeros(1), 0.0, 1.0, cs, aug_tol=1e-4, max_aug=30, p_ref=1.0)
    assert out.converged, out.reason
    assert newton.calls < 30
    # the last change was at most aug_tol; the error of a contraction is below change / (1 − ρ)
    np.testing.assert_allclose(cs.lam_bar, LAM_STAR, rtol=0, atol=1e-4 / (1 - abs(rho)))


def test_a_node_switching_state_forever_still_fails_the_step():
    """Relaxing less must not hide a loop that does not converge: changes that keep
    their size (a period-2 cycle that ω cannot damp, since it is imposed) fail the step."""
    newton = _MapNewton(0.0, [0.05 * (-1) ** k for k in range(40)])
    out = solve_step(newton, np.zeros(1), 0.0, 1.0, _state(), aug_tol=1e-4, max_aug=30, p_ref=1.0)
    assert not out.converged
    assert "augmentations" in out.reason


def _run(rho, burst=(), foresee=False, scale=1.0):
    newton = _MapNewton(rho, burst)
    cs = _state()
    cs.lam_bar[:] = LAM_STAR + scale * (cs.lam_bar - LAM_STAR)
    out = solve_step(newton, np.zeros(1), 0.0, 1.0, cs, aug_tol=1e-4, max_aug=30, p_ref=1.0,
                     foresee_stall=foresee)
    return out, newton.calls, cs.lam_bar


def test_a_stall_foreseen_ends_the_loop_early_and_only_where_it_would_not_converge():
    """With a polish to follow (theory §7.9), the loop stops as stalled once its rate
    would need more than twice its 30 augmentations. Over contraction rates from −0.5 to
    0.99 (and the growing burst of the test above), every loop that converges within 30
    converges the same with the foresight, in as many augmentations to the same
    multipliers; the slow ones it stops are loops that do not converge within 30. For
    the rates the multipliers start 0.1 MPa from the fixed point (50 times the test
    above), so that the first change of the slow loops is 10⁻³."""
    early = 0
    cases = [(rho, (), 50.0) for rho in np.linspace(-0.5, 0.99, 40)]
    cases += [(rho, [1e-3 * (1.3 ** k) * (-1) ** k for k in range(5)], 1.0) for rho in (-0.3, 0.5)]
    for rho, burst, scale in cases:
        plain, n_plain, lam_plain = _run(rho, list(burst), scale=scale)
        fore, n_fore, lam_fore = _run(rho, list(burst), foresee=True, scale=scale)
        if plain.converged:
            assert fore.converged and n_fore == n_plain, rho
            np.testing.assert_array_equal(lam_fore, lam_plain)
        else:
            assert n_plain == 30 and not fore.converged and fore.in_equilibrium
            if n_fore < 30:
                early += 1
                assert "augmentations stall" in fore.reason and n_fore >= 9
    assert early >= 3  # the slowest rates are stopped, after 9 or more augmentations
