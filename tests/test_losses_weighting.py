"""The methods' weights (unitraj_awta/losses/methods.py) and the DAC partition on hand-computed cases
(docs/method.md §1)."""

import math

import pytest
import torch

from unitraj_awta.losses import WTA, AnnealedWTA, DivideAndConquerWTA, EvolvingWTA, RelaxedWTA, dac_partition

# K = 6, winner = index 1, ranking 1 < 2 < 0 < 4 < 3 < 5
DIST6 = torch.tensor([[3.0, 1.0, 2.0, 5.0, 4.0, 6.0]])
KW = {"temperature": 1.0, "top_n": 2, "depth": 1}
WEIGHTINGS = {"wta": WTA(), "rwta": RelaxedWTA(), "ewta": EvolvingWTA(), "dac": DivideAndConquerWTA(), "awta": AnnealedWTA()}


def weights_of(method, dist, *, eps=0.05, **values):
    """q of `method` at the given schedule values (``temperature``, ``top_n``, ``depth``)."""
    return (RelaxedWTA(eps) if method == "rwta" else WEIGHTINGS[method]).weights(dist, values)


def test_wta_one_hot_on_argmin():
    q = weights_of("wta", DIST6)
    assert torch.equal(q, torch.tensor([[0.0, 1, 0, 0, 0, 0]]))


def test_rwta_095_001_at_k6():
    q = weights_of("rwta", DIST6, eps=0.05)
    expect = torch.tensor([[0.01, 0.95, 0.01, 0.01, 0.01, 0.01]])
    torch.testing.assert_close(q, expect, rtol=0, atol=1e-7)


def test_rwta_equals_its_mixture_form():
    # (1 - K eps / (K - 1)) * 1_WTA + eps / (K - 1)   (docs/method.md §1)
    K, eps = 6, 0.05
    d = torch.randn(32, K)
    mix = (1 - K * eps / (K - 1)) * weights_of("wta", d) + eps / (K - 1)
    torch.testing.assert_close(weights_of("rwta", d, eps=eps), mix)


@pytest.mark.parametrize("n, members", [(6, [0, 1, 2, 3, 4, 5]), (3, [0, 1, 2]), (1, [1])])
def test_ewta_uniform_on_n_best(n, members):
    q = weights_of("ewta", DIST6, top_n=n)
    expect = torch.zeros(1, 6)
    expect[0, members] = 1.0 / n
    torch.testing.assert_close(q, expect, rtol=0, atol=1e-7)


def test_dac_partitions_at_k6():
    assert dac_partition(6, 0) == ((0, 1, 2, 3, 4, 5),)
    assert dac_partition(6, 1) == ((0, 1, 2), (3, 4, 5))
    assert dac_partition(6, 2) == ((0, 1), (2,), (3, 4), (5,))
    assert dac_partition(6, 3) == ((0,), (1,), (2,), (3,), (4,), (5,))
    assert dac_partition(6, 7) == dac_partition(6, 3)  # deeper than singletons changes nothing
    assert dac_partition(5, 1) == ((0, 1, 2), (3, 4))  # first half gets ceil(n / 2)


@pytest.mark.parametrize("depth, members", [(0, [0, 1, 2, 3, 4, 5]), (1, [3, 4, 5]), (2, [3, 4]), (3, [4])])
def test_dac_weight_on_the_winners_set(depth, members):
    d = torch.tensor([[5.0, 4.0, 6.0, 3.0, 1.0, 2.0]])  # winner 4
    q = weights_of("dac", d, depth=depth)
    expect = torch.zeros(1, 6)
    expect[0, members] = 1.0 / len(members)
    torch.testing.assert_close(q, expect, rtol=0, atol=1e-7)


def test_awta_is_softmax_of_minus_d_over_t():
    d = torch.tensor([[0.5, 1.5, 2.5]])
    for T in (0.5, 1.0, 3.0):
        e = [math.exp(-x / T) for x in (0.5, 1.5, 2.5)]
        expect = torch.tensor([[v / sum(e) for v in e]])
        torch.testing.assert_close(weights_of("awta", d, temperature=T), expect, rtol=1e-6, atol=0)
    d = torch.rand(64, 64) * 30
    torch.testing.assert_close(weights_of("awta", d, temperature=2.0), torch.softmax(-d / 2.0, -1))


def test_ties():
    d = torch.tensor([[1.0, 0.0, 0.0, 2.0]])
    one = torch.tensor([[0.0, 1.0, 0.0, 0.0]])
    assert torch.equal(weights_of("wta", d), one)  # first index
    assert weights_of("rwta", d, eps=0.3)[0, 1] == pytest.approx(0.7)
    assert torch.equal(weights_of("ewta", d, top_n=1), one)
    assert torch.equal(weights_of("ewta", torch.zeros(1, 5), top_n=2), torch.tensor([[0.5, 0.5, 0, 0, 0]]))
    assert torch.equal(weights_of("dac", d, depth=2), one)
    q = weights_of("awta", d, temperature=1.0)
    assert q[0, 1] == q[0, 2]  # softmax splits equally
    assert torch.equal(weights_of("awta", torch.zeros(2, 6), temperature=1e-8), torch.full((2, 6), 1 / 6))


@pytest.mark.parametrize("method", WEIGHTINGS)
@pytest.mark.parametrize("K", [1, 2, 6, 7, 64])
def test_rows_sum_to_one_and_no_gradient(method, K):
    d = (torch.rand(16, K) * 20).requires_grad_()
    q = weights_of(method, d, **KW)
    assert q.shape == (16, K) and not q.requires_grad and q.grad_fn is None
    assert (q >= 0).all()
    torch.testing.assert_close(q.sum(-1), torch.ones(16))


def test_awta_limits():
    g = torch.Generator().manual_seed(0)
    d = torch.rand(256, 6, generator=g) * 50
    assert torch.equal(weights_of("awta", d, temperature=1e-8), weights_of("wta", d))
    # no overflow / nan at tiny T with large distances either
    big = d * 1e4
    assert torch.equal(weights_of("awta", big, temperature=1e-30), weights_of("wta", big))
    torch.testing.assert_close(weights_of("awta", d, temperature=1e9), torch.full((256, 6), 1 / 6),
                               rtol=0, atol=1e-7)
    assert torch.equal(weights_of("awta", d, temperature=math.inf), torch.full((256, 6), 1 / 6))


def test_half_precision_input_gives_float32_weights():
    q = weights_of("awta", torch.tensor([[0.0, 1.0]], dtype=torch.bfloat16), temperature=1.0)
    assert q.dtype == torch.float32
    assert q[0, 0].item() == pytest.approx(1 / (1 + math.exp(-1)), rel=1e-6)


def test_bad_arguments():
    with pytest.raises(ValueError):
        weights_of("awta", DIST6)  # no temperature
    with pytest.raises(ValueError):
        weights_of("awta", DIST6, temperature=0.0)
    with pytest.raises(ValueError):
        weights_of("ewta", DIST6)
    with pytest.raises(ValueError):
        weights_of("dac", DIST6)
    with pytest.raises(ValueError):
        weights_of("wta", DIST6[0])
