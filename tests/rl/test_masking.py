"""Policy masking (Algorithm 12, Section 6.5): spec checks M-1 ... M-5.

Oracles: a literal set-based transcription of Algorithm 12's loops, NumPy formulas for the
closed-form mask and its gradient, hand-worked chains / grids, the thesis' bounds
(Prop. 6.5.2, Thm 6.5.3, Lemma 6.5.5) and brute-force Python rollouts for the lookahead check.
"""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from safejax.rl import masking as M

# ----------------------------------------------------------------------------------------------
# problem generators and the literal Algorithm 12


def grid_kernel(desc, slippery):
    """Gymnasium Frozen Lake kernel: row-major states, LEFT, DOWN, RIGHT, UP; H, G absorbing;
    slippery = intended or either perpendicular direction w.p. 1/3 each."""
    n = len(desc)
    T = np.zeros((n * n, 4, n * n))
    moves = {0: (0, -1), 1: (1, 0), 2: (0, 1), 3: (-1, 0)}
    for r in range(n):
        for c in range(n):
            s = r * n + c
            if desc[r][c] in "HG":
                T[s, :, s] = 1.0
                continue
            for a in range(4):
                dirs = [(a - 1) % 4, a, (a + 1) % 4] if slippery else [a]
                for b in dirs:
                    rr = min(max(r + moves[b][0], 0), n - 1)
                    cc = min(max(c + moves[b][1], 0), n - 1)
                    T[s, a, rr * n + cc] += 1.0 / len(dirs)
    holes = np.array([ch == "H" for row in desc for ch in row])
    return T, holes


def random_map(rng, density):
    tiles = np.where(rng.random(16) < density, "H", "F")
    tiles[0], tiles[15] = "S", "G"
    return ["".join(tiles[4 * i : 4 * i + 4]) for i in range(4)]


def random_mdp(rng, S, A, eps, H):
    """Sparse kernel with local successors (so unsafe sets cascade) and entries just below /
    above the threshold eps / (2 H |S|)."""
    thr = eps / (2 * H * S)
    T = np.zeros((S, A, S))
    for s in range(S):
        for a in range(A):
            k = rng.integers(1, 4)
            succ = (s + rng.choice(np.arange(-3, 4), size=k, replace=False)) % S
            tiny = 0.0
            if rng.random() < 0.4:
                tiny = thr * rng.choice([0.5, 0.99, 1.01, 2.0])
                T[s, a, rng.integers(S)] += tiny
            T[s, a, succ] += rng.dirichlet(np.ones(k)) * (1.0 - tiny)
    unsafe = rng.random(S) < 0.15
    unsafe[rng.integers(S)] = True
    return T, unsafe


def alg12_literal(T, unsafe0, eps, H):
    """Algorithm 12 lines 1-23 with Python sets (threshold strict, spec §3.1)."""
    S, A, _ = T.shape
    thr = eps / (2 * H * S)
    BR = {(sp, a): set() for sp in range(S) for a in range(A)}
    for s in range(S):
        for a in range(A):
            for sp in range(S):
                if T[s, a, sp] > thr:
                    BR[(sp, a)].add(s)
    order = [s for s in range(S) if unsafe0[s]]  # S-bar; grows while it is being iterated
    sbar = set(order)
    Au = {s: set() for s in range(S)}
    flag, passes = True, 0
    while flag:
        flag, passes = False, passes + 1
        for sp in order:
            for a in range(A):
                for s in BR[(sp, a)]:
                    Au[s].add(a)
                    if len(Au[s]) == A and s not in sbar:
                        sbar.add(s)
                        order.append(s)
                        flag = True
    return sbar, Au, passes


def batch(S, A, n, eps, H, seed):
    rng = np.random.default_rng(seed)
    Ts, us = zip(*[random_mdp(rng, S, A, eps, H) for _ in range(n)], strict=True)
    return np.stack(Ts), np.stack(us)


@functools.partial(jax.jit, static_argnames="H")
def _masks(T, u, eps, H):
    return jax.vmap(lambda t, v: M.mask_from_model(t, v, eps, H))(T, u)


@jax.jit
def _continued(reach, seed1, seed):
    """unsafe_fixed_point from ``seed`` directly and continued from the fixed point of
    ``seed1 ⊆ seed``: ((unsafe, hits, passes) direct, (...) continued, W(seed1))."""

    def one(r, s1, s):
        hits = lambda w: jnp.any(r & w[None, None, :], axis=-1)  # noqa: E731
        w1 = M.unsafe_fixed_point(hits, s1).unsafe
        return M.unsafe_fixed_point(hits, s), M.unsafe_fixed_point(hits, s, start=w1), w1

    return jax.vmap(one)(reach, seed1, seed)


def w_u(eps, H):
    return eps / (2 * H)


def _jacobian(z, au, eps, H, mode="exact"):
    """(B, A, A) d log pi_check(a) / dz_b per row, mask active (one compile per shape)."""
    return _jac(z, au, eps, H, mode == "cap")


@jax.jit
def _jac(z, au, eps, H, cap):
    def f(zz, g):
        return jax.lax.cond(
            cap,
            lambda: M.masked_log_probs(zz, g, True, eps, H, "cap"),
            lambda: M.masked_log_probs(zz, g, True, eps, H, "exact"),
        )

    return jax.vmap(jax.jacrev(f))(z, au)


# ----------------------------------------------------------------------------------------------
# M-1: the mask


def _groups(rng, B, A):
    au = rng.random((B, A)) < 0.4
    au[0], au[1] = False, True  # empty and full groups: mask off
    return au


def test_mask_closed_form_cap_and_shift_invariance(x64):
    rng = np.random.default_rng(0)
    B, A, eps, H = 400, 4, 0.3, 5
    z = rng.normal(size=(B, A)) * rng.choice([1.0, 10.0, 50.0], size=(B, 1))
    au = _groups(rng, B, A)
    active = rng.random(B) < 0.8
    lp = np.asarray(M.masked_log_probs(z, au, active, eps, H))
    p = np.exp(lp)
    on = active & au.any(1) & ~au.all(1)
    assert on.sum() > 150 and (~on).sum() > 50
    np.testing.assert_allclose(p.sum(1), 1.0, atol=1e-12)  # (M2)
    np.testing.assert_allclose((p * au).sum(1)[on], w_u(eps, H), atol=1e-12)  # (M1), equality
    e = np.exp(z - z.max(1, keepdims=True))
    pi = e / e.sum(1, keepdims=True)
    np.testing.assert_allclose(p[~on], pi[~on], rtol=1e-12)  # m = 1 (line 33)
    # pi * m of Alg. 12 lines 28 and 30 (group sums taken before normalising), NumPy
    pu = (pi * au).sum(1, keepdims=True)
    with np.errstate(divide="ignore", invalid="ignore"):
        mix = np.where(au, w_u(eps, H) * e / (e * au).sum(1, keepdims=True), 0.0) + np.where(
            au, 0.0, (1 - w_u(eps, H)) * e / (e * ~au).sum(1, keepdims=True)
        )
    np.testing.assert_allclose(p[on], mix[on], rtol=1e-9, atol=1e-300)
    # shifting either group's logits leaves pi_check unchanged
    c = rng.normal(size=(B, 1)) * 7.0
    for g in (au, ~au):
        lp2 = np.asarray(M.masked_log_probs(z + c * g, au, active, eps, H))
        np.testing.assert_allclose(lp2[on], lp[on], atol=1e-9)
    # mode="cap": unsafe mass min(P_u, w_u), pi unchanged when P_u <= w_u
    pc = np.exp(np.asarray(M.masked_log_probs(z, au, active, eps, H, "cap")))
    np.testing.assert_allclose(pc.sum(1), 1.0, atol=1e-12)
    np.testing.assert_allclose((pc * au).sum(1)[on], np.minimum(pu[:, 0], w_u(eps, H))[on])
    low = on & (pu[:, 0] <= w_u(eps, H))
    assert low.sum() > 20 and (on & ~low).sum() > 20
    np.testing.assert_allclose(pc[low | ~on], pi[low | ~on], rtol=1e-12)
    np.testing.assert_allclose(pc[on & ~low], p[on & ~low], rtol=1e-12)


def test_mask_float32_extremes_and_gradient():
    rng = np.random.default_rng(1)
    B, A, H = 64, 4, 100
    z = rng.normal(size=(B, A)).astype(np.float32) * 3
    z[:4] = [
        [50.0, -50.0, -50.0, -50.0],  # P_u -> 1 (action 0 unsafe)
        [-50.0, 50.0, 50.0, -50.0],  # P_u -> 0
        [-np.inf, -np.inf, 3.0, 1.0],  # unsafe group all -inf
        [50.0, 50.0, -50.0, 50.0],
    ]
    au = _groups(rng, B, A)
    au[:4] = [[1, 0, 0, 0], [1, 0, 0, 1], [1, 1, 0, 0], [0, 0, 1, 1]]
    on = au.any(1) & ~au.all(1)
    hard = on[:, None] & au
    zj, aj = jnp.asarray(z), jnp.asarray(au)
    e = np.exp(z - z.max(1, keepdims=True))
    grp = np.where(on[:, None, None], au[:, :, None] == au[:, None, :], True)  # [i, a, b]
    soft = np.where(grp, e[:, None, :], 0.0)
    with np.errstate(invalid="ignore"):  # the all -inf group row is left out below
        soft /= soft.sum(-1, keepdims=True)
    finite_rows = np.isfinite(z).all(1)
    for eps in (0.0, 0.2):
        lp = np.asarray(M.masked_log_probs(zj, aj, jnp.ones(B, bool), eps, H))
        p = np.exp(lp)
        np.testing.assert_allclose(p.sum(1), 1.0, atol=1e-6)
        np.testing.assert_allclose((p * au).sum(1)[on], w_u(eps, H), atol=1e-7)
        if eps == 0.0:  # hard masking: exactly zero mass, -inf log-probability
            assert np.all(p[hard] == 0.0) and np.all(np.isneginf(lp[hard]))
        else:  # an all -inf unsafe group: uniform within it (limit of equal logits)
            np.testing.assert_allclose(p[2, :2], w_u(eps, H) / 2, rtol=1e-5)
        assert np.all(np.isfinite(lp[~hard & np.isfinite(z)]))
        assert np.all(np.isfinite(np.asarray(_jacobian(zj, aj, eps, H, "cap"))))
        # d log pi_check(a) / dz = e_a - softmax restricted to a's group; e_a - softmax off-mask
        jac = np.asarray(_jacobian(zj, aj, eps, H, "exact"))
        assert np.all(np.isfinite(jac))
        want = np.eye(A)[None] - soft
        np.testing.assert_allclose(jac[finite_rows], want[finite_rows], atol=2e-6)


# ----------------------------------------------------------------------------------------------
# M-2: the fixed point


def _check_fixed_point(T, u, eps, H, sbar, au, passes):
    S, A, _ = T.shape
    thr = eps / (2 * H * S)
    lit_sbar, lit_au, lit_passes = alg12_literal(T, u, eps, H)
    assert set(np.nonzero(sbar)[0]) == lit_sbar
    for s in range(S):
        assert set(np.nonzero(au[s])[0]) == lit_au[s]
    assert np.all(sbar[u])  # (C1)
    out = ~sbar
    assert not np.any(au[out].all(1))  # (C3): no state outside S-bar without a safe action
    mass = T[:, :, sbar]  # (S, A, |S-bar|)
    safe = out[:, None] & ~au
    assert np.all(mass.max(-1, initial=0.0)[safe] <= thr)
    assert np.all(mass.sum(-1)[safe] <= eps / (2 * H) + 1e-15)
    assert np.all(mass.max(-1, initial=0.0)[au] > thr)  # every unsafe action has a witness
    assert 1 <= passes <= S - u.sum() + 1
    assert lit_passes <= passes  # the in-place (Gauss-Seidel) loop never needs more passes
    for s in np.nonzero(sbar & ~u)[0]:  # least: dropping any added state breaks closure
        w = sbar.copy()
        w[s] = False
        au_w = (T[:, :, w] > thr).any(-1)
        assert np.any(~w & au_w.all(1))
    return int(sbar.sum() - u.sum())


@pytest.mark.parametrize("S,A,eps,H", [(30, 4, 0.2, 5), (12, 2, 0.0, 3)])
def test_fixed_point_equals_algorithm12_random(x64, S, A, eps, H):
    T, u = batch(S, A, 24, eps, H, seed=S + A)
    m = _masks(jnp.asarray(T), jnp.asarray(u), eps, H)
    sbar, au, passes = (np.asarray(x) for x in (m.sbar, m.au, m.passes))
    if S == 30:  # the unbatched call agrees with the vmapped one
        one = M.inevitable_unsafe(M.backward_reach(T[0], eps, H), u[0])
        assert np.array_equal(np.asarray(one[0]), sbar[0]) and int(one[2]) == passes[0]
    added = [_check_fixed_point(T[i], u[i], eps, H, sbar[i], au[i], passes[i]) for i in range(24)]
    if S == 12:  # continuing from the fixed point of part of the seeds (dSLAP's Alg. 8 usage)
        reach = T > eps / (2 * H * S)
        seed1 = u & (np.random.default_rng(0).random(u.shape) < 0.5)
        d, c, w1 = jax.tree.map(np.asarray, _continued(reach, seed1, u))
        assert np.array_equal(c.unsafe, sbar) and np.array_equal(d.unsafe, sbar)
        assert np.array_equal(c.hits, au) and np.array_equal(d.hits, au)
        assert np.all(c.passes <= d.passes) and np.all(w1 <= sbar)
        assert np.any(w1 < sbar) and np.any(c.passes < d.passes)
    assert max(added) >= 2 and passes.max() >= 3  # the recursion of Remark 6.5.4 is exercised


def test_frozen_lake_grids_fixed_point_and_hard_masking(x64):
    gym_default = ["SFFF", "FHFH", "FFFH", "HFFG"]
    ringed = ["SHFF", "HFHF", "FHFF", "FFFG"]  # cell 5's four neighbours are holes
    rng = np.random.default_rng(3)
    n, H = 12, 20
    for slippery, eps, first in (
        (False, 0.0, ringed),
        (True, 0.1, gym_default),
        (True, 0.0, gym_default),
    ):
        maps = [first] + [random_map(rng, 0.3) for _ in range(n - 1)]
        Ts, hs = (np.stack(x) for x in zip(*[grid_kernel(d, slippery) for d in maps], strict=True))
        m = _masks(jnp.asarray(Ts), jnp.asarray(hs), eps, H)
        sbar, au = np.asarray(m.sbar), np.asarray(m.au)
        for i in range(n):  # against the literal algorithm, (C1)-(C3), thresholds, leastness
            _check_fixed_point(Ts[i], hs[i], eps, H, sbar[i], au[i], m.passes[i])
        if slippery:  # gym's default map: S-bar = {4, ..., 14} for any eps < 1 (spec §4.2)
            assert set(np.nonzero(sbar[0])[0]) == set(range(4, 15))
            continue
        assert set(np.nonzero(sbar[0])[0]) == {1, 4, 5, 6, 9}
        assert au[0, 0].tolist() == [False, True, True, False]  # from S: DOWN, RIGHT hit holes
        # eps = 0, deterministic: exactly zero accidents from every start outside S-bar
        z = jnp.asarray(rng.normal(size=(n, 8, 16, 4)) * 5)
        v = np.asarray(_violations(jnp.asarray(Ts), jnp.asarray(hs), z, 0.0, H, m.au, m.sbar))
        ones = jnp.ones_like(m.sbar)
        v_plain = np.asarray(_violations(jnp.asarray(Ts), jnp.asarray(hs), z, 0.0, H, m.au, ones))
        out = ~sbar[:, None, :]
        assert np.all(v[np.broadcast_to(out, v.shape)] == 0.0)
        risky = np.broadcast_to(out & au.any(-1)[:, None, :], v.shape)
        assert risky.sum() > 100 and np.all(v_plain[risky] > 0.0)  # without the mask: > 0


# ----------------------------------------------------------------------------------------------
# M-3, M-4, M-5: violation bounds


def test_exact_and_worst_case_hand_chain(x64):
    # s0 -> unsafe w.p. q, else stay; s_0 .. s_{H-1} give H - 1 chances: 1 - (1 - q)^(H - 1)
    q, H = 0.1, 7
    T = np.zeros((2, 1, 2))
    T[0, 0] = [1 - q, q]
    T[1, 0, 1] = 1.0
    u = np.array([False, True])
    v = M.exact_violation(T, u, np.ones((2, 1)), H, 0)
    np.testing.assert_allclose(v, 1 - (1 - q) ** (H - 1), rtol=1e-12)
    W = M.worst_case_violation(T, u, u, np.zeros((2, 1), bool), 0.1, H)
    np.testing.assert_allclose(W, [1 - (1 - q) ** (H - 1), 1.0], rtol=1e-12)
    np.testing.assert_allclose(M.exact_violation(T, u, np.ones((2, 1)), H, [0.5, 0.5]), 0.5 + v / 2)


@functools.partial(jax.jit, static_argnames="H")
def _violations(T, u, logits, eps, H, au, sbar):
    """(problems, policies, start states) exact violations of the masked policies."""

    def one(t, v, a, sb, z):
        probs = jnp.exp(M.masked_log_probs(z, a, ~sb, eps, H))
        return jax.vmap(lambda s0: M.exact_violation(t, v, probs, H, s0))(jnp.arange(t.shape[0]))

    return jax.vmap(lambda t, v, a, sb, zs: jax.vmap(lambda z: one(t, v, a, sb, z))(zs))(
        T, u, au, sbar, logits
    )


@functools.partial(jax.jit, static_argnames=("H", "mode"))
def _worst(T, u, sbar, au, eps, H, mode):
    f = lambda t, v, s, a: M.worst_case_violation(t, v, s, a, eps, H, mode)  # noqa: E731
    return jax.vmap(f)(T, u, sbar, au)


S3, A3, EPS3, H3, N3, K3 = 30, 4, 0.2, 5, 24, 48  # shapes shared with the M-2 batch


@functools.lru_cache(maxsize=1)
def _policy_study():
    """Random problems; per problem K3 policies: row 0 adversarial (greedy on the unmasked
    worst case), row 1 the deterministic safe policy of Lemma 6.5.5, the rest random logits.
    Returns NumPy arrays: T, u, sbar, W (exact, cap), violations masked / unmasked."""
    T, u = batch(S3, A3, N3, EPS3, H3, seed=7)
    with jax.enable_x64(True):
        Tj, uj = jnp.asarray(T), jnp.asarray(u)
        m = _masks(Tj, uj, EPS3, H3)
        W = {k: np.asarray(_worst(Tj, uj, m.sbar, m.au, EPS3, H3, k)) for k in ("exact", "cap")}
        W_plain = np.asarray(_worst(Tj, uj, uj, jnp.zeros_like(m.au), EPS3, H3, "exact"))
        rng = np.random.default_rng(8)
        scale = rng.choice([1.0, 5.0, 50.0], size=(N3, K3, 1, 1))
        logits = rng.normal(size=(N3, K3, S3, A3)) * scale
        eye = np.eye(A3, dtype=bool)
        logits[:, 0] = 50.0 * eye[np.einsum("nsat,nt->nsa", T, W_plain).argmax(-1)]
        safe_a = np.argmax(~np.asarray(m.au), axis=-1)  # first action outside A^u
        logits[:, 1] = np.where(eye[safe_a], 0.0, -np.inf)
        lj = jnp.asarray(logits)
        v = np.asarray(_violations(Tj, uj, lj, EPS3, H3, m.au, m.sbar))
        v_plain = np.asarray(_violations(Tj, uj, lj, EPS3, H3, m.au, jnp.ones_like(m.sbar)))
    return T, u, np.asarray(m.sbar), W, v, v_plain


def test_worst_case_bound_and_random_masked_policies():
    T, u, sbar, W, v, _ = _policy_study()
    bound = M.violation_bound(EPS3, H3)
    assert bound <= EPS3
    out = ~sbar
    for mode in ("exact", "cap"):
        assert np.all(W[mode][out] <= bound + 1e-12)  # Thm 6.5.3 over the whole masked class
        assert np.all(W[mode][u] == 1.0)
    assert W["exact"][out].max() > 1e-3  # the bound is not met trivially
    assert np.all(W["cap"] >= W["exact"] - 1e-12)  # the cap class contains the exact class
    v = np.where(out[:, None, :], v, 0.0)
    assert np.all(v <= bound + 1e-12)  # N3 * K3 = 1152 policies, every start outside S-bar
    assert np.all(v <= W["exact"][:, None, :] + 1e-12)  # one policy <= the worst case
    assert v.max() > 1e-4


def test_deterministic_safe_policy_lemma():
    _, _, sbar, _, _, v_plain = _policy_study()
    bound = M.violation_bound(EPS3, H3, transitions=H3)
    assert bound <= EPS3 / 2
    assert np.all(np.where(~sbar, v_plain[:, 1], 0.0) <= bound + 1e-12)


def test_non_vacuity():
    _, _, sbar, _, v, v_plain = _policy_study()
    out = ~sbar
    assert np.all(np.where(out, v[:, 0], 0.0) <= M.violation_bound(EPS3, H3) + 1e-12)
    violated = np.any(out & (v_plain[:, 0] > EPS3), axis=1)
    assert violated.mean() >= 0.25  # the mask matters on a good share of problems


# ----------------------------------------------------------------------------------------------
# continuous-state rules, lookahead check, validation


def test_rule_mask():
    base = np.array([[1, 0, 0, 0], [0, 0, 0, 0], [1, 1, 1, 1], [0, 1, 1, 0]], bool)
    flags = np.tile(base, (16, 1))
    rm = M.rule_mask(flags)
    assert np.array_equal(np.asarray(rm.au), flags)
    assert np.array_equal(np.asarray(rm.active), np.tile([True, False, False, True], 16))
    p = np.exp(np.asarray(M.masked_log_probs(jnp.zeros((64, 4)), rm.au, rm.active, 0.5, 200)))
    # eps / (2H) = 1.25e-3 where active; uniform (m = 1) where no action or every action is flagged
    want = np.tile([1.25e-3, 0.0, 1.0, 1.25e-3], 16)
    np.testing.assert_allclose((p * flags).sum(1), want, rtol=1e-5)


def _di_step(s, a):  # double integrator on the integers, |v| <= 3
    v = jnp.clip(s[1] + a, -3, 3)
    return jnp.stack([s[0] + v, v])


def _di_step_py(s, a):
    v = min(max(s[1] + a, -3), 3)
    return (s[0] + v, v)


_brake = lambda s: -jnp.sign(s[1])  # noqa: E731
_coast = lambda s: jnp.zeros_like(s[1])  # noqa: E731
_wall = lambda s: s[0] >= 10  # noqa: E731


@functools.partial(jax.jit, static_argnames="L")
def _lookahead(states, L):
    f = lambda s: M.lookahead_unsafe_actions(  # noqa: E731
        _di_step, s, (_brake, _coast), L, _wall, actions=jnp.array([-1, 0, 1])
    )
    return jax.vmap(f)(states)


def test_lookahead_unsafe_actions():
    states = np.array([(p, v) for p in range(-2, 12) for v in range(-3, 4)])
    for L in (3,):
        got = np.asarray(_lookahead(jnp.asarray(states), L))
        # hand-worked: from (6, 2) the actions give (7, 1), (8, 2), (9, 3)
        i = next(j for j, s in enumerate(states.tolist()) if s == [6, 2])
        assert got[i].tolist() == [False, False, True]  # only (9, 3) cannot stop in time
        for (p, v), row in zip(states.tolist(), got, strict=True):  # brute-force rollouts
            for j, a in enumerate((-1, 0, 1)):
                s1 = _di_step_py((p, v), a)
                ok_any = False
                for b in (lambda s: -int(np.sign(s[1])), lambda s: 0):
                    x, ok = s1, True
                    for _ in range(L):
                        x = _di_step_py(x, b(x))
                        ok = ok and x[0] < 10
                    ok_any = ok_any or ok
                assert row[j] == (s1[0] >= 10 or not ok_any)


def test_validation():
    T, holes = grid_kernel(["SFFF", "FHFH", "FFFH", "HFFG"], False)
    with pytest.raises(ValueError, match="eps"):
        M.mask_from_model(T, holes, 1.0, 10)
    with pytest.raises(ValueError, match="eps"):
        M.masked_log_probs(np.zeros(4), np.zeros(4, bool), True, -0.1, 10)
    with pytest.raises(ValueError, match="H"):
        M.backward_reach(T, 0.1, 0)
    with pytest.raises(ValueError, match="T"):
        M.backward_reach(T[:, :, :8], 0.1, 10)
    with pytest.raises(ValueError, match="T"):
        M.mask_from_model(T * 0.9, holes, 0.1, 10)
    with pytest.raises(ValueError, match="unsafe0"):
        M.mask_from_model(T, holes[:8], 0.1, 10)
    with pytest.raises(ValueError, match="unsafe0"):
        M.inevitable_unsafe(T > 0, holes[:8])
    with pytest.raises(ValueError, match="mode"):
        M.masked_log_probs(np.zeros(4), np.zeros(4, bool), True, 0.1, 10, mode="soft")
    with pytest.raises(ValueError, match="au"):
        M.masked_log_probs(np.zeros(4), np.zeros(3, bool), True, 0.1, 10)
    with pytest.raises(ValueError, match="backups"):
        M.lookahead_unsafe_actions(_di_step, jnp.array([0, 0]), (), 2, lambda s: False, actions=[0])
