"""The permutation-invariant teammate encoder: equivariance, failed teammates dropping
out, one set of weights for every team size, the warm start from a joint-input model, and loading
a model for another team size."""

import dataclasses

import numpy as np
import pytest
import torch

from plumetrace.envs.features import team_layout
from plumetrace.errors import PlumetraceError
from plumetrace.learning.checkpoint import save_model
from plumetrace.learning.config import LearnerConfig
from plumetrace.learning.policy import load_policy
from plumetrace.learning.qlearner import QLearner, learner_features, make_network
from plumetrace.policies.base import TaskInfo

TEAM = LearnerConfig(
    hidden=8,
    embed=6,
    action_embed=4,
    shared=True,
    layer_norm=True,
    teammates=True,
    fault_features=True,
    delta_features=True,
)


def columns_for(config: LearnerConfig, n_agents: int) -> list[str]:
    """The input columns of a learner with ``config`` on a task that tells the found count."""
    return learner_features(config, found_count=True).names(n_agents)


def team_net(n_agents: int, config: LearnerConfig = TEAM, seed: int = 0):
    columns = columns_for(config, n_agents)
    return make_network(config, n_agents, len(columns), seed=seed, columns=columns), columns


def random_inputs(columns, n_agents, rng, batch=5, steps=4):
    x = torch.from_numpy(rng.random((batch, steps, len(columns))).astype(np.float32))
    for i in range(n_agents):
        x[..., columns.index(f"a{i}.alive")] = 1.0
    return x, torch.from_numpy(rng.integers(0, 7, size=(n_agents, batch, steps)))


def drones_permuted(x, columns, perm):
    """x with drone perm[i]'s block moved into drone i's columns."""
    layout = team_layout(columns, len(perm))
    out = x.clone()
    for i, j in enumerate(perm):
        out[..., layout.blocks[i]] = x[..., layout.blocks[j]]
    return out


def q_of(net, x, prev):
    return net(x.unsqueeze(0).expand(net.n_agents, *x.shape), prev)[0]


def test_the_layout_finds_every_drones_block_in_one_key_order():
    columns = columns_for(TEAM, 3)
    layout = team_layout(columns, 3)
    assert layout.swarm == ("found",) and columns[layout.swarm_columns[0]] == "found"
    for i in range(3):
        assert [columns[c] for c in layout.blocks[i]] == [f"a{i}.{k}" for k in layout.keys]
    assert layout.keys[layout.alive] == "alive"
    with pytest.raises(PlumetraceError, match="a1.x"):
        team_layout([name for name in columns if name != "a1.x"], 3)
    with pytest.raises(PlumetraceError, match="shared"):
        LearnerConfig(teammates=True, shared=False)


def test_relabelling_the_drones_relabels_their_q_values():
    net, columns = team_net(3)
    x, prev = random_inputs(columns, 3, np.random.default_rng(0))
    perm = [2, 0, 1]
    q = q_of(net, x, prev)
    q_perm = q_of(net, drones_permuted(x, columns, perm), prev[perm])
    torch.testing.assert_close(q_perm, q[perm], rtol=1e-5, atol=1e-5)


def test_a_failed_teammate_drops_out_as_if_the_team_were_smaller():
    rng = np.random.default_rng(1)
    big, columns3 = team_net(3)
    small, columns2 = team_net(2)
    small.load_state_dict(big.state_dict())  # no weight depends on the team size
    x3, prev3 = random_inputs(columns3, 3, rng)
    x3[..., columns3.index("a2.alive")] = 0.0
    x2 = x3[..., [columns3.index(name) for name in columns2]]
    torch.testing.assert_close(q_of(big, x3, prev3)[:2], q_of(small, x2, prev3[:2]), rtol=1e-5, atol=1e-5)
    x3[..., columns3.index("a2.alive")] = 1.0  # alive, the third drone is heard
    assert not torch.allclose(q_of(big, x3, prev3)[:2], q_of(small, x2, prev3[:2]))


def test_a_lone_drone_has_no_teammates_and_the_step_path_agrees():
    net, columns = team_net(1)
    x, prev = random_inputs(columns, 1, np.random.default_rng(2), steps=3)
    q_seq = q_of(net, x, prev)
    state = net.initial_state(x.shape[0])
    for t in range(x.shape[1]):
        q_t, state = net.step(x[:, t].unsqueeze(0), prev[:, :, t], state)
        torch.testing.assert_close(q_t, q_seq[:, :, t], rtol=1e-5, atol=1e-5)


def test_the_warm_start_acts_as_agent_zero_of_the_joint_model(tmp_path):
    joint = dataclasses.replace(TEAM, teammates=False, fault_features=False)
    columns_joint = columns_for(joint, 2)
    old = make_network(joint, 2, len(columns_joint), seed=3, columns=columns_joint)
    with torch.no_grad():
        old.agent_emb.normal_()
    path = save_model(tmp_path / "joint.pt", old.state_dict(), joint.__dict__, 2, len(columns_joint), True, (4, 4, 1))
    net, columns = team_net(2)
    learner = QLearner(TEAM, 2, len(columns), columns=columns)
    learner.start_from(path, columns)
    x, prev = random_inputs(columns, 2, np.random.default_rng(4))
    x_joint = x[..., [columns.index(name) for name in columns_joint]]
    q_old, q_new = q_of(old, x_joint, prev), q_of(learner.online, x, prev)
    torch.testing.assert_close(q_new[0], q_old[0], rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(learner.target.state_dict()["mate_w"], learner.online.state_dict()["mate_w"])


def test_a_team_model_starts_a_run_with_more_inputs_and_acts_as_before(tmp_path):
    """visit_global added to a trained team model: its rows start at zero, so Q is unchanged."""
    small = dataclasses.replace(TEAM, visit_features=True, visit_reach=2)
    old, columns_small = team_net(3, small, seed=2)
    path = save_model(tmp_path / "team.pt", old.state_dict(), small.__dict__, 3, len(columns_small), True, (4, 4, 1))
    wide = dataclasses.replace(small, visit_global=True)
    columns = columns_for(wide, 2)
    learner = QLearner(wide, 2, len(columns), columns=columns)
    learner.start_from(path, columns)
    x, prev = random_inputs(columns, 2, np.random.default_rng(6))
    narrow = team_net(2, small)[1]
    x_small = x[..., [columns.index(name) for name in narrow]]
    reference = make_network(small, 2, len(narrow), columns=narrow)
    reference.load_state_dict(old.state_dict())
    torch.testing.assert_close(q_of(learner.online, x, prev), q_of(reference, x_small, prev), rtol=1e-5, atol=1e-5)
    with pytest.raises(PlumetraceError, match="does not have"):
        QLearner(small, 2, len(narrow), columns=narrow).start_from(
            save_model(
                tmp_path / "wide.pt", learner.online.state_dict(), wide.__dict__, 2, len(columns), True, (4, 4, 1)
            ),
            narrow,
        )


def task(n_agents):
    return TaskInfo(
        grid_shape=(4, 4, 1),
        cell_size=1.0,
        n_agents=n_agents,
        n_sources=1,
        wind_direction=0.0,
        scheme="paper",
        max_steps=20,
        observe_found_count=False,
        faults=True,
    )


def test_one_team_model_acts_for_every_team_size_and_a_joint_one_only_for_its_own(tmp_path):
    net, columns = team_net(2)
    path = save_model(tmp_path / "team.pt", net.state_dict(), TEAM.__dict__, 2, len(columns), True, (4, 4, 1))
    for n in (1, 3, 5):
        policy = load_policy(path, task(n))
        obs = np.zeros((3, n * 4 + 2 * n), dtype=np.float32)
        obs[:, 4 * n : 5 * n] = 1.0  # every drone alive
        actions, _ = policy.act(obs, policy.initial_state(3), np.ones(3, dtype=bool), env_state=_found(3))
        assert actions.shape == (3, n) and ((actions >= 0) & (actions < 6)).all()
    joint = dataclasses.replace(TEAM, teammates=False)
    columns_joint = columns_for(joint, 2)
    plain = make_network(joint, 2, len(columns_joint), columns=columns_joint)
    path = save_model(tmp_path / "joint.pt", plain.state_dict(), joint.__dict__, 2, len(columns_joint), True, (4, 4, 1))
    with pytest.raises(PlumetraceError, match="teammate encoder"):
        load_policy(path, task(3))


def _found(n_envs):
    return type("State", (), {"found": np.zeros((n_envs, 1), dtype=bool)})()
