"""One torch thread per action (issue 28): a policy's action is computed on one thread, in this process and in
every worker, and the process's own thread setting is put back after it."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest
import torch

from fpctl import executors
from fpctl.controllers import make
from fpctl.controllers.sac import shipped_policy
from fpctl.learn import nets
from fpctl.learn.nets import PolicyNet, torch_threads
from fpctl.learn.policy import load_policy


@pytest.fixture
def threads() -> Iterator[None]:
    """The test may change torch's thread setting; it is put back after."""
    before = torch.get_num_threads()
    yield
    torch.set_num_threads(before)


def _watch(net: PolicyNet) -> list[int]:
    """The thread setting torch has while ``net`` computes, one entry per forward pass."""
    seen: list[int] = []
    net.latent[0].register_forward_pre_hook(lambda *_: seen.append(torch.get_num_threads()))
    return seen


def _obs(n: int = 9) -> np.ndarray:
    return np.random.default_rng(0).uniform(-1.0, 1.0, n)


def test_an_action_is_computed_on_one_thread_and_the_setting_put_back(threads):
    net = make("sac").net
    seen = _watch(net)
    torch.set_num_threads(3)  # a process that chose three threads for its own work
    net.act(_obs())
    assert seen == [1] and torch.get_num_threads() == 3


def test_a_policy_is_loaded_on_one_thread(threads, monkeypatch):
    """Reading the weights (checked finite, copied into the network) is small tensor work too."""
    seen: list[int] = []
    isfinite = torch.isfinite
    monkeypatch.setattr(torch, "isfinite", lambda t: seen.append(torch.get_num_threads()) or isfinite(t))
    torch.set_num_threads(3)
    load_policy(shipped_policy(42))
    assert seen and set(seen) == {1} and torch.get_num_threads() == 3


def test_the_setting_is_put_back_when_the_computation_fails(threads):
    net = PolicyNet(9, 2, (8, 8, 4))

    def fail(*_):
        raise RuntimeError("in the trunk")

    net.latent[0].register_forward_pre_hook(fail)
    torch.set_num_threads(3)
    with pytest.raises(RuntimeError, match="in the trunk"):
        net.act(_obs())
    assert torch.get_num_threads() == 3


def test_none_leaves_the_process_setting(threads, monkeypatch):
    monkeypatch.setattr(nets, "INFERENCE_THREADS", None)
    net = make("sac").net
    seen = _watch(net)
    torch.set_num_threads(3)
    net.act(_obs())
    assert seen == [3]


def test_the_actions_are_the_same_on_any_number_of_threads(threads, monkeypatch):
    net = make("sac").net
    observations = np.random.default_rng(1).uniform(-1.0, 1.0, (20, 9))
    one = np.array([net.act(o) for o in observations])
    monkeypatch.setattr(nets, "INFERENCE_THREADS", None)
    torch.set_num_threads(3)
    many = np.array([net.act(o) for o in observations])
    np.testing.assert_allclose(one, many, rtol=0, atol=1e-6)


def test_a_process_on_one_thread_already_is_not_touched(threads, monkeypatch):
    """The workers run on one thread from their start: nothing is set per action there."""
    torch.set_num_threads(1)
    calls: list[int] = []
    monkeypatch.setattr(torch, "set_num_threads", calls.append)
    with torch_threads(1):
        pass
    with torch_threads(None):
        pass
    assert calls == []


def _threads_in_a_worker(_: int) -> tuple[list[int], int]:
    """In a worker process: the setting during the shipped policy's action, and the worker's own."""
    net = make("sac").net
    seen = _watch(net)
    net.act(_obs())
    return seen, torch.get_num_threads()


def test_every_worker_computes_actions_on_one_thread(threads):
    torch.set_num_threads(2)
    got: dict[int, tuple[list[int], int]] = {}
    executors.run(_threads_in_a_worker, [0, 1], got.__setitem__, workers=2)
    assert got == {0: ([1], 1), 1: ([1], 1)}
    executors.run(_threads_in_a_worker, [0], got.__setitem__, workers=1)  # in this process
    assert got[0] == ([1], 2)
