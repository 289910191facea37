"""The natural-gradient step with a KL trust region: conjugate gradient on Fisher-vector products and a backtracking
line search (TRPO / OmniSafe's NaturalPG; docs/algorithms.md §GDA).

Usable with any loss: :meth:`NaturalGradient.step` takes a :class:`~torchrl_cmdp.optim.trust_region.TrustRegionProblem`,
two closures — the per-problem loss to minimise and the per-problem mean ``KL(π_old ‖ π_θ)`` from a fixed reference
``π_old`` (the policy before the step). Parameters whose
leading ``problem_dims`` dims index independent problems (stacked per-seed networks) get one conjugate-gradient
solve, one step size and one line search per problem, batched: no problem's step depends on another's.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterable

import torch
from torch.optim import Optimizer

from torchrl_cmdp.optim.trust_region import Closure, TrustRegionProblem
from torchrl_cmdp.utils import as_hyperparameter, check_count, expand_right

logger = logging.getLogger(__name__)


class NaturalGradient(Optimizer):
    """``θ ← θ + β^j · √(2δ / xᵀFx) · x`` with ``x ≈ −F⁻¹ ∇ℓ`` and the first ``j`` of the line search that is
    accepted (docs/algorithms.md §GDA):

    * ``Fv = ∇_θ (∇_θ KL̄(θ) · v) + damping · v``: double back-propagation of the mean KL at ``θ = θ_old``;
    * ``x`` by ``cg_iters`` conjugate-gradient iterations on ``F x = −∇ℓ``;
    * step ``j = 0, 1, …, backtrack_steps − 1`` of size ``backtrack_coeff^j`` of the full step, accepted when the
      loss decreases and ``KL̄ ≤ max_kl``; if none is, the step is rejected (``θ`` stays ``θ_old``), logged and
      counted in :attr:`rejected`.

    Defaults are OmniSafe's (15 CG iterations, damping 0.1, ``δ = 0.01``, 15 steps of factor 0.8).

    Args:
        params: the policy's parameters.
        max_kl: ``δ > 0``, the trust region's radius in mean KL.
        damping: ``≥ 0``, added to the Fisher's diagonal.
        cg_iters: conjugate-gradient iterations.
        backtrack_steps: line-search trials.
        backtrack_coeff: the line search's shrink factor in ``(0, 1)``.
        problem_dims: the number of leading parameter dims that index independent problems (``0``: one problem).
        fisher_subsample: ``k ≥ 1``: the caller's Fisher-vector products may use every ``k``-th sample (OpenAI
            baselines' TRPO uses 5; OmniSafe 1, the default); read by
            :class:`~torchrl_cmdp.updates.TrustRegionStep`, which passes such a ``fisher_kl`` to :meth:`step`.
    """

    def __init__(
        self,
        params: Iterable,
        *,
        max_kl: float = 0.01,
        damping: float = 0.1,
        cg_iters: int = 15,
        backtrack_steps: int = 15,
        backtrack_coeff: float = 0.8,
        problem_dims: int = 0,
        fisher_subsample: int = 1,
    ) -> None:
        defaults = {
            "max_kl": float(as_hyperparameter(max_kl, "max_kl (delta)")),
            "damping": float(as_hyperparameter(damping, "damping", low_inclusive=True)),
            "cg_iters": check_count(cg_iters, "cg_iters"),
            "backtrack_steps": check_count(backtrack_steps, "backtrack_steps"),
            "backtrack_coeff": float(as_hyperparameter(backtrack_coeff, "backtrack_coeff", high=1.0)),
        }
        super().__init__(params, defaults)
        if len(self.param_groups) != 1:
            raise ValueError("NaturalGradient takes one parameter group (one trust region).")
        self.problem_dims = check_count(problem_dims, "problem_dims", minimum=0)
        self.fisher_subsample = check_count(fisher_subsample, "fisher_subsample")
        self.rejected = 0

    # ------------------------------------------------------------------------------------------------ helpers
    @property
    def _params(self) -> list[torch.Tensor]:
        return [p for p in self.param_groups[0]["params"] if p.requires_grad]

    def _dot(self, a: list[torch.Tensor], b: list[torch.Tensor]) -> torch.Tensor:
        """Per-problem inner product ``Σ_params Σ_{non-problem dims} a·b`` (``[*P]``)."""
        n = self.problem_dims
        return sum((x * y).flatten(n).sum(-1) if x.ndim > n else x * y for x, y in zip(a, b, strict=True))

    def _scale(self, factor: torch.Tensor, v: list[torch.Tensor]) -> list[torch.Tensor]:
        return [expand_right(factor.to(x), x.ndim) * x for x in v]

    def _fvp(self, kl_grads: tuple[torch.Tensor, ...], v: list[torch.Tensor]) -> list[torch.Tensor]:
        """``F v + damping · v`` from ``∇KL̄`` (:meth:`kl_gradients`), per problem."""
        inner = sum((g * x).sum() for g, x in zip(kl_grads, v, strict=True))
        hv = torch.autograd.grad(inner, self._params, retain_graph=True)
        damping = self.param_groups[0]["damping"]
        return [h.detach() + damping * x for h, x in zip(hv, v, strict=True)]

    def kl_gradients(self, kl_fn: Closure) -> tuple[torch.Tensor, ...]:
        """``∇KL̄`` with its graph, at the current parameters: what :meth:`solve`'s Fisher-vector products use."""
        return torch.autograd.grad(kl_fn().sum(), self._params, create_graph=True)

    def solve(self, kl_grads: tuple[torch.Tensor, ...], rhs: list[torch.Tensor]) -> list[torch.Tensor]:
        """``(F + damping·I)⁻¹ rhs`` per problem by ``cg_iters`` conjugate-gradient iterations."""
        x = [torch.zeros_like(v) for v in rhs]
        r = [v.clone() for v in rhs]
        p = [v.clone() for v in rhs]
        rr = self._dot(r, r)
        tiny = torch.finfo(rr.dtype).tiny
        for _ in range(self.param_groups[0]["cg_iters"]):
            Ap = self._fvp(kl_grads, p)
            pAp = self._dot(p, Ap)
            alpha = torch.where(pAp > 0, rr / pAp.clamp_min(tiny), torch.zeros_like(rr))
            x = [xi + a for xi, a in zip(x, self._scale(alpha, p), strict=True)]
            r = [ri - a for ri, a in zip(r, self._scale(alpha, Ap), strict=True)]
            rr_new = self._dot(r, r)
            beta = torch.where(rr > 0, rr_new / rr.clamp_min(tiny), torch.zeros_like(rr))
            p = [ri + bp for ri, bp in zip(r, self._scale(beta, p), strict=True)]
            rr = rr_new
            if bool((rr < 1e-20).all()):
                break
        return x

    def direction(self, loss_fn: Closure, kl_fn: Closure) -> tuple[list[torch.Tensor], torch.Tensor, torch.Tensor]:
        """``(x, xᵀFx, loss)``: the conjugate-gradient solution of ``(F + damping·I) x = −∇ℓ`` per problem (``F``
        the Hessian of ``kl_fn`` at the current parameters), its Fisher norm and the loss before the step."""
        try:
            loss = loss_fn()
            grads = torch.autograd.grad(loss.sum(), self._params)
            kl_grads = self.kl_gradients(kl_fn)
        except RuntimeError as error:
            if "second time" not in str(error) and "does not require grad" not in str(error):
                raise
            raise ValueError(
                "NaturalGradient.step calls loss_fn and kl_fn several times, and each call must build a new graph "
                "from the current parameters (a closure returning a tensor computed once, e.g. from a batch's stored "
                "loc/scale, fails); use loss.trust_region_problem(batch) (docs/algorithms.md §GDA)."
            ) from None
        x = self.solve(kl_grads, [-g.detach() for g in grads])
        xFx = self._dot(x, self._fvp(kl_grads, x))
        return x, xFx, loss.detach()

    @torch.no_grad()
    def line_search(
        self,
        full_step: list[torch.Tensor],
        kl_fn: Closure,
        acceptable: Callable[[], torch.Tensor],
        shape: torch.Size,
        what: str,
    ) -> dict[str, torch.Tensor]:
        """Trials ``θ_old + β^j · full_step``, ``j = 0 … backtrack_steps − 1``, per problem: the first where
        ``acceptable()`` holds (a ``[*P]`` mask at the trial parameters) and ``KL̄ ≤ δ`` is kept; a problem with none
        keeps ``θ_old`` (logged, counted in :attr:`rejected`). ``shape``: the problems' (``[*P]``). Returns
        ``accepted``, ``step_fraction``, ``kl``."""
        group = self.param_groups[0]
        params = self._params
        start = [q.detach().clone() for q in params]
        accepted = torch.zeros(shape, dtype=torch.bool)
        fraction = torch.zeros(shape, dtype=start[0].dtype)
        trial = torch.ones(shape, dtype=start[0].dtype)
        kl_after = torch.zeros(shape, dtype=start[0].dtype)
        for _ in range(group["backtrack_steps"]):
            frac = torch.where(accepted, fraction, trial)
            for q, q0, s in zip(params, start, self._scale(frac, full_step), strict=True):
                q.copy_(q0 + s)
            new_kl = kl_fn().detach()
            good = torch.isfinite(new_kl) & (new_kl <= group["max_kl"]) & acceptable() & ~accepted
            fraction = torch.where(good, trial, fraction)
            kl_after = torch.where(good, new_kl, kl_after)
            accepted |= good
            if bool(accepted.all()):
                break
            trial = trial * group["backtrack_coeff"]
        for q, q0, s in zip(params, start, self._scale(fraction, full_step), strict=True):
            q.copy_(q0 + s)  # rejected problems: fraction 0, θ_old
        n_rejected = int((~accepted).sum())
        if n_rejected:
            self.rejected += n_rejected
            logger.info("%s: the line search found no step for %d problem(s); kept θ_old.", what, n_rejected)
        return {"accepted": accepted, "step_fraction": fraction, "kl": kl_after}

    # ------------------------------------------------------------------------------------------------ the step
    def step(self, problem: TrustRegionProblem) -> dict[str, torch.Tensor]:  # type: ignore[override]
        """One trust-region step on ``problem`` (:class:`~torchrl_cmdp.optim.trust_region.TrustRegionProblem`):
        ``problem.loss()`` the per-problem loss ``[*P]`` (a scalar for one problem), ``problem.kl()`` the
        per-problem mean ``KL(π_old ‖ π_θ)``; both are re-evaluated during the line search, which accepts a trial
        where the loss decreases; ``problem.fisher_kl`` (default ``kl``) is the KL whose Hessian gives the
        Fisher-vector products.

        The contract (docs/algorithms.md §GDA): the step computes its own gradients (``torch.autograd.grad`` of the
        closures; no ``backward`` and no ``zero_grad`` around it), and it calls each closure several times — the
        gradient, the Fisher-vector products, every line-search trial — so each call must build a new graph from
        the parameters as they are then, with the reference policy ``π_old`` fixed beforehand without gradients.
        A :class:`~torchrl_cmdp.optim.trust_region.TrustRegionLoss`'s ``trust_region_problem(batch)`` makes the
        problem of a batch; a closure that returns a tensor computed once is named in a ``ValueError``.

        Returns per problem: ``accepted`` (bool), ``step_fraction`` (``β^j``, 0 if rejected) and ``kl`` after the
        step.
        """
        loss_fn, kl_fn = problem.loss, problem.kl
        x, xFx, loss_old = self.direction(loss_fn, problem.fisher)
        ok_norm = torch.isfinite(xFx) & (xFx > 0)
        scale = torch.where(ok_norm, (2 * self.param_groups[0]["max_kl"] / xFx.clamp_min(1e-30)).sqrt(), 0.0)

        def improves() -> torch.Tensor:
            new_loss = loss_fn().detach()
            return torch.isfinite(new_loss) & (new_loss < loss_old) & ok_norm

        return self.line_search(self._scale(scale, x), kl_fn, improves, loss_old.shape, "natural gradient")


def mean_kl(
    reference: torch.distributions.Distribution,
    current: torch.distributions.Distribution,
    actions: torch.Tensor,
    reference_log_prob: torch.Tensor,
) -> torch.Tensor:
    """``KL(π_old ‖ π_θ)`` per sample: analytic where torch has it for the pair, else the non-negative sampled
    estimate ``(r − 1) − log r`` at the collected actions, ``r = π_θ(a)/π_old(a)`` (whose Hessian at ``θ_old`` is
    the empirical Fisher)."""
    try:
        return torch.distributions.kl_divergence(reference, current)
    except NotImplementedError:
        log_ratio = current.log_prob(actions) - reference_log_prob
        return log_ratio.exp() - 1.0 - log_ratio


__all__ = ["NaturalGradient", "mean_kl"]
