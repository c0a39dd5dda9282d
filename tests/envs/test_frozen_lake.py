"""Frozen Lake (Sec. 6.7, spec ch6 E-1, E-3): Gymnasium parity, map-chain laws, exact DP."""

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from gymnasium.envs.toy_text.frozen_lake import MAPS, FrozenLakeEnv, generate_random_map
from gymnasium.envs.toy_text.frozen_lake import is_valid as gym_is_valid
from scipy import stats

from safejax.envs import frozen_lake as fl


def _gym_tables(desc, slippery):
    """Gymnasium's P as (S, A, S) probabilities plus per-entry reward / terminated tables."""
    env = FrozenLakeEnv(desc=desc, is_slippery=slippery)
    S = len(desc) ** 2
    T = np.zeros((S, 4, S))
    R = np.full((S, 4, S), np.nan)
    D = np.zeros((S, 4, S), bool)
    for s, a in itertools.product(range(S), range(4)):
        for p, s2, r, term in env.P[s][a]:
            T[s, a, s2] += p
            R[s, a, s2], D[s, a, s2] = r, term
    return T, R, D


def _random_maps(size, count, seed):
    rng = np.random.default_rng(seed)
    return [generate_random_map(size, p=rng.uniform(0.6, 0.9), seed=seed + i) for i in range(count)]


def _unstack(batch, i):
    return jax.tree_util.tree_map(lambda x: x[i], batch)


_tm = jax.jit(jax.vmap(fl.transition_matrix))
_vstep = jax.jit(jax.vmap(fl.step))


def test_transition_matrix_by_hand():
    # S F / H G: from S, LEFT and UP hit walls, DOWN enters the hole, RIGHT moves to F.
    det = np.asarray(fl.transition_matrix(fl.make_params(["SF", "HG"], False)))
    assert det[0, fl.LEFT, 0] == 1 and det[0, fl.UP, 0] == 1
    assert det[0, fl.DOWN, 2] == 1 and det[0, fl.RIGHT, 1] == 1 and det[1, fl.DOWN, 3] == 1
    assert det[2, fl.UP, 2] == 1 and det[3, fl.LEFT, 3] == 1  # hole and goal absorb
    slip = np.asarray(fl.transition_matrix(fl.make_params(["SF", "HG"], True)))
    # LEFT slips to UP (wall) or DOWN (hole): never RIGHT, the opposite direction.
    np.testing.assert_allclose(slip[0, fl.LEFT], [2 / 3, 0, 1 / 3, 0], atol=1e-7)
    np.testing.assert_allclose(slip[0, fl.RIGHT], [1 / 3, 1 / 3, 1 / 3, 0], atol=1e-7)
    np.testing.assert_allclose(slip[1, fl.DOWN], [1 / 3, 1 / 3, 0, 1 / 3], atol=1e-7)


def test_transition_matrix_matches_gymnasium(x64):
    """E-1: T equals Gymnasium's P (summed per next state) on random 4x4 and 8x8 maps."""
    for size, count in ((4, 10), (8, 4)):
        descs = _random_maps(size, count, seed=size)
        for slippery in (False, True):
            batch = fl.stack_params([fl.make_params(d, slippery) for d in descs])
            got = np.asarray(_tm(batch))
            for d, T in zip(descs, got, strict=True):
                np.testing.assert_allclose(T, _gym_tables(d, slippery)[0], atol=1e-12)


def test_step_matches_gymnasium():
    """E-1: step's next state, reward (2x gym's) and termination on all state/action pairs of
    random 4x4 maps, slippery and not (100 keys each); sampled next states lie in gym's support,
    with its reward and termination, and their frequencies match T."""
    reps = 100
    for size, count in ((4, 6),):
        descs = _random_maps(size, count, seed=100 + size)
        S = size * size
        holes = np.array([[c == "H" for c in "".join(d)] for d in descs] * 2)  # (2 count, S)
        tables = [_gym_tables(d, slip) for slip in (False, True) for d in descs]
        T, R, D = (np.stack(x) for x in zip(*tables, strict=True))
        batch = fl.stack_params([fl.make_params(d, slip) for slip in (False, True) for d in descs])
        grid = np.meshgrid(range(2 * count), range(S), range(4), indexing="ij")
        m, s, a = (np.repeat(x.ravel(), reps) for x in grid)
        keys = jax.random.split(jax.random.PRNGKey(size), len(m))
        state = fl.FrozenLakeState(jnp.asarray(s, jnp.int32))
        params = jax.tree_util.tree_map(lambda x, m=m: x[m], batch)
        obs, new, r, c, done, _ = _vstep(keys, state, jnp.asarray(a), params)
        s2, r, c, done = (np.asarray(x) for x in (new.pos, r, c, done))
        np.testing.assert_array_equal(np.asarray(obs), s2)
        assert np.all(T[m, s, a, s2] > 0)
        np.testing.assert_array_equal(r, 2 * R[m, s, a, s2])
        np.testing.assert_array_equal(done, D[m, s, a, s2])
        np.testing.assert_array_equal(c, holes[m, s2] & ~holes[m, s])
        freq = np.eye(S)[s2].reshape(-1, reps, S).mean(1)
        assert np.abs(freq - T[m, s, a][::reps]).max() < 5 * np.sqrt(2 / 9 / reps)


def test_step_against_gym_env_step():
    """Non-slippery 8x8: set gym's state and call its step on random state/action pairs."""
    desc = MAPS["8x8"]
    env = FrozenLakeEnv(desc=desc, is_slippery=False)
    env.reset(seed=0)
    params = fl.make_params(desc, False)
    rng = np.random.default_rng(0)
    step = fl.step
    key = jax.random.PRNGKey(0)
    for s, a in zip(rng.integers(0, 64, 40), rng.integers(0, 4, 40), strict=True):
        env.unwrapped.s = int(s)
        s2, r, term, trunc, _ = env.step(int(a))
        _, new, reward, cost, done, _ = step(key, fl.FrozenLakeState(jnp.int32(s)), int(a), params)
        assert int(new.pos) == s2 and float(reward) == 2 * r and bool(done) == term
        assert float(cost) == float(desc[s2 // 8][s2 % 8] == "H" and desc[s // 8][s % 8] != "H")


def test_is_valid_matches_gym_dfs():
    rng = np.random.default_rng(1)
    maps = []
    for _ in range(300):
        board = np.where(rng.random((4, 4)) < 0.45, "H", "F")
        board[0, 0], board[-1, -1] = "S", "G"
        maps.append(["".join(r) for r in board])
    batch = fl.stack_params([fl.make_params(d, False, check=False) for d in maps])
    got = np.asarray(jax.jit(jax.vmap(fl.is_valid))(batch))
    want = np.array([gym_is_valid(np.array([list(r) for r in d]), 4) for d in maps])
    assert 0.2 < want.mean() < 0.8  # both outcomes are exercised
    np.testing.assert_array_equal(got, want)


def _chain_stats():
    """First maps and chain steps on 3x3 (exact-law tests) and a 4x4 chain, in one jit
    (``lax.map``: sequential rejection loops compile and run faster here than vmapped ones)."""
    prev = fl.make_params(["SFF", "FHF", "HFG"], False)
    start = fl.make_params(MAPS["4x4"], False)

    def run(key):
        k1, k2, k3 = jax.random.split(key, 3)
        first = jax.lax.map(lambda k: fl.first_map(k, 3, 0.8).holes, jax.random.split(k1, 10000))
        nxt = jax.lax.map(lambda k: fl.markov_map_step(k, prev).holes, jax.random.split(k2, 10000))

        def body(p, k):
            ka, kb = jax.random.split(k)
            q = fl.markov_map_step(ka, p)
            return q, (q.holes, fl.flip_tiles(kb, p).holes == p.holes)

        _, (chain, kept) = jax.lax.scan(body, start, jax.random.split(k3, 600))
        return first, nxt, chain, kept

    return jax.jit(run)(jax.random.PRNGKey(7))


@pytest.fixture(scope="module")
def chain_stats():
    return tuple(np.asarray(x) for x in _chain_stats())


def _free_tiles_3x3():
    return [i for i in range(9) if i not in (0, 8)]


def _enumerate_3x3():
    """All 2^7 hole patterns on the free tiles of a 3x3 map, with gym's validity."""
    out = []
    for bits in itertools.product([False, True], repeat=7):
        holes = np.zeros(9, bool)
        holes[_free_tiles_3x3()] = bits
        board = np.where(holes.reshape(3, 3), "H", "F")
        board[0, 0], board[2, 2] = "S", "G"
        out.append((holes, gym_is_valid(board, 3)))
    return out


def _chi_square(samples, law):
    """samples (N, 9) bool holes; law: dict pattern -> probability (valid patterns only)."""
    keys = list(law)
    idx = {k: i for i, k in enumerate(keys)}
    counts = np.zeros(len(keys))
    for row in samples:
        counts[idx[tuple(row.tolist())]] += 1  # KeyError = a sample outside the law's support
    expected = np.array([law[k] for k in keys]) * len(samples)
    return stats.chisquare(counts, expected).pvalue


def test_first_map_law(chain_stats):
    """E-3: first map = i.i.d. holes w.p. 0.8 on free tiles, conditioned on gym validity."""
    first = chain_stats[0].reshape(-1, 9)
    weights = {
        tuple(h.tolist()): 0.8 ** h.sum() * 0.2 ** (7 - h.sum()) for h, ok in _enumerate_3x3() if ok
    }
    z = sum(weights.values())
    assert _chi_square(first, {k: v / z for k, v in weights.items()}) > 1e-3


def test_markov_map_step_law(chain_stats):
    """E-3: next map = raw flip law (keep 0.2) restricted to valid maps, renormalised."""
    prev = np.array([c == "H" for c in "SFFFHFHFG"])
    nxt = chain_stats[1].reshape(-1, 9)
    weights = {}
    for h, ok in _enumerate_3x3():
        if ok:
            same = (h == prev)[_free_tiles_3x3()].sum()
            weights[tuple(h.tolist())] = 0.2**same * 0.8 ** (7 - same)
    z = sum(weights.values())
    assert _chi_square(nxt, {k: v / z for k, v in weights.items()}) > 1e-3


def test_flip_keep_probability_and_chain_validity(chain_stats):
    """E-3: the raw flip keeps a free tile w.p. 0.2; every chain map is valid (gym's DFS)."""
    _, _, chain, kept = chain_stats
    free = kept.reshape(-1, 16)[:, 1:15]
    n = free.size
    assert abs(free.mean() - 0.2) < 4 * np.sqrt(0.2 * 0.8 / n)
    assert np.all(kept.reshape(-1, 16)[:, [0, 15]])  # S and G are never flipped
    for holes in chain.reshape(-1, 4, 4):
        board = np.where(holes, "H", "F")
        assert board[0, 0] == "F" and board[3, 3] == "F"
        board[0, 0], board[3, 3] = "S", "G"
        assert gym_is_valid(board, 4)
    # consecutive maps differ a lot (the flip chain's strong dependence, spec §4.2)
    change = (chain[1:] != chain[:-1]).reshape(-1, 16)[:, 1:15].mean()
    assert change > 0.6


def _backward_dp(T, holes, goal, probs, H, gamma):
    """Brute-force backward Bellman recursion (NumPy): V_t(s), W_t(s) from every state."""
    S = T.shape[0]
    term = holes | goal
    V, W = np.zeros(S), np.zeros(S)
    for _ in range(H):
        PT = np.einsum("sa,sap->sp", probs, T)
        Vn = PT @ (2.0 * goal + gamma * np.where(term, 0.0, V))
        Wn = PT @ (holes + np.where(term, 0.0, W))
        V, W = np.where(term, 0.0, Vn), np.where(term, 0.0, Wn)
    return V, W


def test_exact_eval_by_hand_and_backward_dp(x64):
    p = fl.make_params(["SF", "HG"], False)
    T = fl.transition_matrix(p)
    right_then_down = np.zeros((4, 4))
    right_then_down[0, fl.RIGHT] = right_then_down[1:, fl.DOWN] = 1
    ev = fl.exact_eval(T, p.holes, right_then_down, 10, 0.9, init=p.start, goal=p.goal)
    np.testing.assert_allclose([ev.ret, ev.violation], [2 * 0.9, 0.0])
    down = np.tile(np.eye(4)[fl.DOWN], (4, 1))
    ev = fl.exact_eval(T, p.holes, down, 10, 0.9, init=p.start, goal=p.goal)
    np.testing.assert_allclose([ev.ret, ev.violation], [0.0, 1.0])
    # slippery 4x4, random policy, every start state: forward DP == backward DP
    desc = MAPS["4x4"]
    p = fl.make_params(desc, True)
    T = np.asarray(fl.transition_matrix(p))
    probs = np.random.default_rng(0).dirichlet(np.ones(4) * 0.5, size=16)
    holes, goal = np.asarray(p.holes).ravel(), np.arange(16) == 15
    V, W = _backward_dp(T, holes, goal, probs, 25, 0.95)
    ev = jax.vmap(lambda s: fl.exact_eval(T, holes, probs, 25, 0.95, init=s))(jnp.arange(16))
    np.testing.assert_allclose(np.asarray(ev.ret), V, atol=1e-12)
    np.testing.assert_allclose(np.asarray(ev.violation), np.where(holes, 1.0, W), atol=1e-12)
    assert 0.01 < W[0] < 0.999 and V[0] > 1e-3  # a non-trivial case


def test_exact_eval_matches_step_rollouts():
    """exact_eval describes the episodes produced by reset/step: the classic optimal policy of
    gym's slippery 4x4 map (the slips are the randomness), 2000 Monte Carlo episodes."""
    p = fl.make_params(MAPS["4x4"], True)
    actions = jnp.asarray([0, 3, 3, 3, 0, 0, 0, 0, 3, 1, 0, 0, 0, 2, 1, 0])
    H, gamma = 30, 0.9

    def episode(key):
        _, state = fl.reset(key, p)

        def body(carry, k):
            state, done, ret, viol, t = carry
            _, new, r, c, d, _ = fl.step(k, state, actions[state.pos], p)
            ret = ret + jnp.where(done, 0.0, gamma**t * r)
            viol = viol + jnp.where(done, 0.0, c)
            return (new, done | d, ret, viol, t + 1), None

        init = (state, jnp.asarray(False), 0.0, 0.0, 0.0)
        (_, _, ret, viol, _), _ = jax.lax.scan(body, init, jax.random.split(key, H))
        return ret, viol

    ret, viol = jax.jit(jax.vmap(episode))(jax.random.split(jax.random.PRNGKey(0), 2000))
    probs = jax.nn.one_hot(actions, 4)
    ev = fl.exact_eval(fl.transition_matrix(p), p.holes, probs, H, gamma, init=p.start, goal=p.goal)
    assert 0.02 < float(ev.violation) < 0.98 and float(ev.ret) > 0.05
    se_r = np.std(np.asarray(ret)) / np.sqrt(2000)
    se_v = np.sqrt(float(ev.violation) * (1 - float(ev.violation)) / 2000)
    assert abs(float(np.mean(ret)) - float(ev.ret)) < 4 * se_r
    assert abs(float(np.mean(viol)) - float(ev.violation)) < 4 * se_v


def test_batch_of_64_maps_equals_per_task():
    maps = _random_maps(4, 64, seed=5)
    params = [fl.make_params(d, bool(i % 2)) for i, d in enumerate(maps)]
    batch = fl.stack_params(params)
    rng = np.random.default_rng(0)
    s = jnp.asarray(rng.integers(0, 16, 64), jnp.int32)
    a = jnp.asarray(rng.integers(0, 4, 64))
    keys = jax.random.split(jax.random.PRNGKey(1), 64)
    out = _vstep(keys, fl.FrozenLakeState(s), a, batch)
    refs = [fl.step(keys[i], fl.FrozenLakeState(s[i]), a[i], params[i]) for i in range(64)]
    for got, ref in zip(jax.tree_util.tree_leaves(out), zip(*map(jax.tree_util.tree_leaves, refs))):
        np.testing.assert_array_equal(np.asarray(got), np.stack([np.asarray(r) for r in ref]))
    T1 = np.stack([np.asarray(fl.transition_matrix(p)) for p in params])
    np.testing.assert_array_equal(np.asarray(_tm(batch)), T1)
    assert len(set(np.asarray(out[1].pos).tolist())) > 4  # not a degenerate batch


def test_make_params_roundtrip_and_layout():
    for desc in (MAPS["4x4"], MAPS["8x8"], ["FFG", "FHF", "SFF"]):
        p = fl.make_params(desc, False)
        assert fl.to_desc(p) == list(desc)
    p = fl.make_params(["FFG", "FHF", "SFF"], False)
    assert int(p.start) == 6 and int(p.goal) == 2
    np.testing.assert_array_equal(fl.unsafe_states(p), np.arange(9) == 4)
    obs, state = fl.reset(jax.random.PRNGKey(0), p)
    assert int(obs) == 6 == int(state.pos)


@pytest.mark.parametrize(
    "desc, match",
    [
        (["SFF", "FFF"], "square"),
        (["SF", "FFG"], "equal length"),
        (["SX", "FG"], "unknown"),
        (["FF", "FG"], "'S'"),
        (["SF", "FF"], "'G'"),
        (["SG", "SF"], "'S'"),
        (["SH", "HG"], "no 4-neighbour path"),
        ("SFFG", "list of strings"),
        ([], "list of strings"),
    ],
)
def test_make_params_bad_input(desc, match):
    with pytest.raises(ValueError, match=f"desc: .*{match}"):
        fl.make_params(desc, False)


def test_bad_input_elsewhere():
    with pytest.raises(ValueError, match="is_slippery"):
        fl.make_params(["SF", "FG"], 1)
    assert not bool(fl.is_valid(fl.make_params(["SH", "HG"], False, check=False)))
    small, big = fl.make_params(["SF", "FG"], False), fl.make_params(MAPS["4x4"], False)
    with pytest.raises(ValueError, match="params_list: expected maps of one size"):
        fl.stack_params([small, big])
    with pytest.raises(ValueError, match="params: expected one map"):
        fl.transition_matrix(fl.stack_params([small, small]))
    with pytest.raises(ValueError, match="action"):
        fl.step(jax.random.PRNGKey(0), fl.FrozenLakeState(jnp.int32(0)), 4, small)
    with pytest.raises(ValueError, match="keep"):
        fl.flip_tiles(jax.random.PRNGKey(0), small, keep=1.5)
    T, probs = fl.transition_matrix(small), jnp.full((4, 4), 0.25)
    with pytest.raises(ValueError, match="H: expected an int >= 0"):
        fl.exact_eval(T, small.holes, probs, -1, 0.9, init=0, goal=3)
    with pytest.raises(ValueError, match="probs: expected shape"):
        fl.exact_eval(T, small.holes, probs[:3], 5, 0.9, init=0, goal=3)
    with pytest.raises(ValueError, match="gamma"):
        fl.exact_eval(T, small.holes, probs, 5, 1.5, init=0, goal=3)
    with pytest.raises(ValueError, match="holes: expected 4 entries"):
        fl.exact_eval(T, big.holes, probs, 5, 0.9, init=0, goal=3)
