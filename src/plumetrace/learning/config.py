"""Settings of the Q-learner: network shape, update rule and input options.

Plain data with no torch, so the training config and the CLI's ``--help`` can read them without
loading the networks. The learner that uses them is learning/qlearner.py.
"""

from __future__ import annotations

from dataclasses import dataclass

from plumetrace.config import check_at_least, check_finite
from plumetrace.errors import check

LOSSES = ("mse", "huber")


@dataclass(frozen=True)
class LearnerConfig:
    """Network and update settings of the Q-learner (presets in presets/learners.toml)."""

    recurrent: bool = True
    """LSTM over the action-observation history (else a feed-forward layer on the current input)."""
    double: bool = True
    """Double-Q target (online argmax, target value; Eq. ddrqn-loss) instead of the target max."""
    action_input: bool = True
    """Feed the agent's previous action (embedded one-hot) to the network (paper Fig. 3)."""
    hidden: int = 1024
    """LSTM (or dense) hidden units per agent (paper: 1024)."""
    embed: int = 64
    """Observation embedding units per agent."""
    action_embed: int = 16
    """Previous-action embedding units per agent (with action_input)."""
    lr: float = 0.001
    """Adam learning rate (paper: 0.001)."""
    gamma: float = 0.999
    """Discount factor (paper: 0.999)."""
    tau: float = 0.01
    """Soft target update rate (paper: 0.01)."""
    batch_size: int = 768
    """Windows per agent per update (paper: 768)."""
    seq_len: int = 75
    """Trained transitions per window (paper: 75)."""
    burn_in: int = 0
    """Extra leading transitions per window that only warm up the LSTM state (0: zero state)."""
    n_step: int = 1
    """Return horizon of the targets (1 = the paper's one-step target)."""
    loss: str = "mse"
    """TD loss: "mse" (the paper's) or "huber"."""
    grad_clip: float = 0.0
    """Clip the global gradient norm to this value (0 = off, the paper)."""
    delta_features: bool = False
    """Add each agent's change of log reading since the previous step to the input (beyond the paper)."""
    mask_invalid: bool = False
    """Leave moves off the grid out of greedy choices, exploration and targets (beyond the paper)."""
    visit_features: bool = False
    """Tell each agent which of its moves lead to cells the swarm has visited (envs/features.py; beyond the paper)."""
    visit_reach: int = 1
    """With visit_features: also the visited share of the cells 2..visit_reach moves away per direction."""
    visit_global: bool = False
    """With visit_features: also the visited share of the half-grid beyond each move (envs/features.py)."""
    fault_features: bool = False
    """Tell each agent every drone's alive flag and message age (docs/faults.md; all alive and
    current when the task has no faults), so a model can work on after a teammate fails."""
    shared: bool = False
    """One network for every agent, with a learned agent-index embedding (beyond the paper)."""
    teammates: bool = False
    """With shared: the permutation-invariant teammate encoder instead of the agent index and the
    joint input layer (networks.py), so one model acts for any team size (docs/faults.md)."""
    layer_norm: bool = False
    """LayerNorm on the embedding and the LSTM output, as in PQN (beyond the paper)."""
    wind_frame: bool = False
    """Observe and act in the wind's frame, turned by the anemometer's heading (learning/frame.py)."""
    lam: float = 0.65
    """lambda of the Q(lambda) targets of the rollout path (the replay path uses n_step)."""
    reward_scale: float = 1.0
    """Rewards are multiplied by this in the targets (the task's reward is reported unscaled)."""
    evidence_top: int = 0
    """Tell each drone its offsets to this many most likely source cells of the swarm's evidence
    map, and how spread the map is (learning/evidence.py; 0 = off; beyond the paper)."""
    source_head: float = 0.0
    """Weight of an auxiliary loss: a head on the LSTM state predicts the cells of the sources not
    yet found, per axis, trained on the true sources (privileged during training, unused when
    acting; rollout path; 0 = off; beyond the paper)."""
    average_policy: bool = False
    """Validate and save the Polyak average of the online weights (the target network, rate tau)
    instead of the latest weights: a steadier greedy policy (beyond the paper)."""

    def __post_init__(self) -> None:
        check_finite(self, "learner")
        check_at_least(
            self,
            "learner",
            {
                1: ("hidden", "embed", "action_embed", "batch_size", "seq_len", "n_step", "visit_reach"),
                0: ("burn_in", "evidence_top"),
            },
        )
        check(self.lr > 0, f"learner lr={self.lr!r} must be > 0")
        check(0 <= self.gamma <= 1, f"learner gamma={self.gamma!r} must be in [0, 1]")
        check(0 < self.tau <= 1, f"learner tau={self.tau!r} must be in (0, 1]")
        check(self.loss in LOSSES, f"learner loss={self.loss!r} is not one of {', '.join(LOSSES)}")
        check(self.grad_clip >= 0, f"learner grad_clip={self.grad_clip!r} must be >= 0")
        check(0 <= self.lam <= 1, f"learner lam={self.lam!r} must be in [0, 1]")
        check(self.reward_scale > 0, f"learner reward_scale={self.reward_scale!r} must be > 0")
        check(self.source_head >= 0, f"learner source_head={self.source_head!r} must be >= 0")
        check(self.recurrent or not self.source_head, "learner source_head > 0 needs recurrent=true (the LSTM state)")
        check(self.visit_features or not self.visit_global, "learner visit_global=true needs visit_features=true")
        check(self.shared or not self.teammates, "learner teammates=true needs shared=true (one network for all)")


def network_parameters(config: LearnerConfig, n_agents: int, n_features: int, hidden: int | None = None) -> int:
    """About how many weights the Q-network of ``config`` has (networks.QNetwork; the teammate
    encoder counted as a joint input layer); ``hidden`` replaces config.hidden. For the size
    checks that run before a network is built (errors.check_size), so plain arithmetic."""
    h = config.hidden if hidden is None else hidden
    e, k = config.embed, 1 if config.shared else n_agents
    width = e + (config.action_embed if config.action_input else 0)
    core = 4 * h * (width + h + 2) if config.recurrent else h * (width + 1)
    per_agent = (n_features + 1) * e + 7 * config.action_embed + core + 7 * h + 4 * (e + h)
    return k * per_agent + n_agents * e
