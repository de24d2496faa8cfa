"""Parameter counts of the built networks against the paper's architecture, counted independently.

The paper prints no parameter counts, so nothing can be checked against a printed number. Instead
this test rebuilds the networks as plain ``torch.nn`` modules from the paper's Appendix
"Architecture" listings (MLPBlock, ResidualBlock, SimbaBlock, Embedding, ROSEREncoder; the actor
and critic "follow SimBa": a trunk, then heads) and from MR.Q for the encoder without OS (the paper:
"the embedding follows the original MR.Q": Linear-LN-ELU-Linear-LN-ELU-Linear with parameter-free
LayerNorms), counts their parameters with ``numel``, and compares with the library's Agent. It
shares no code with ``roser_lib.params`` or ``roser_lib.networks``. Dimensions are the paper's
DMC tasks (its Table "DMC": Dog Run 223/38, Humanoid Run 67/24), at the paper scale; the encoder's
z_a/z_sa widths are MR.Q's (256/512), which the paper's table prints swapped (see config.py).
"""
import pytest
import torch
from torch import nn

from roser_lib.agent import Agent
from roser_lib.config import preset

PAPER_TASKS = {"dmc:dog-run": (223, 38), "dmc:humanoid-run": (67, 24)}


@pytest.fixture(autouse=True)
def no_weight_init(monkeypatch):
    """Counting needs shapes, not values: skip the (QR-heavy, ~10 s at paper size) initialisers."""
    for name in ("orthogonal_", "kaiming_normal_", "xavier_uniform_"):
        monkeypatch.setattr(torch.nn.init, name, lambda tensor, *args, **kwargs: tensor)


# ---- the paper's listings (Appendix "Architecture"), as written there
class MLPBlock(nn.Module):
    def __init__(self, input_dim, hidden_dim):
        super().__init__()
        self.fc1, self.fc2 = nn.Linear(input_dim, hidden_dim), nn.Linear(hidden_dim, hidden_dim)


class ResidualBlock(nn.Module):
    def __init__(self, hidden_dim):
        super().__init__()
        self.layer_norm = nn.LayerNorm(hidden_dim)
        self.fc1, self.fc2 = nn.Linear(hidden_dim, hidden_dim * 4), nn.Linear(hidden_dim * 4, hidden_dim)


class SimbaBlock(nn.Module):
    def __init__(self, num_blocks, input_dim, hidden_dim):
        super().__init__()
        self.fc = nn.Linear(input_dim, hidden_dim)
        self.residual_blocks = nn.ModuleList([ResidualBlock(hidden_dim) for _ in range(num_blocks)])
        self.layer_norm = nn.LayerNorm(hidden_dim)


class Embedding(SimbaBlock):  # with OS
    def __init__(self, num_blocks, input_dim, hidden_dim, output_dim):
        super().__init__(num_blocks, input_dim, hidden_dim)
        self.head = nn.Linear(hidden_dim, output_dim)


class MRQEmbedding(nn.Module):  # without OS: MR.Q's Linear-LN-ELU-Linear-LN-ELU-Linear, LNs without parameters
    def __init__(self, input_dim, hidden_dim, output_dim):
        super().__init__()
        self.l1, self.l2, self.l3 = (nn.Linear(input_dim, hidden_dim), nn.Linear(hidden_dim, hidden_dim),
                                     nn.Linear(hidden_dim, output_dim))


class ROSEREncoder(nn.Module):
    def __init__(self, state_dim, hidden_dim, action_dim, zs_dim, za_dim, zsa_dim, num_bins, num_blocks, simba):
        super().__init__()
        emb = (lambda i, o: Embedding(num_blocks, i, hidden_dim, o)) if simba else (
            lambda i, o: MRQEmbedding(i, hidden_dim, o))
        self.zs = emb(state_dim, zs_dim)
        self.fc = nn.Linear(action_dim, za_dim)
        self.zsa = emb(zs_dim + za_dim, zsa_dim)
        self.model = nn.Linear(zsa_dim, num_bins + zs_dim + 1)


def trunk(simba, blocks, input_dim, hidden_dim):
    return SimbaBlock(blocks, input_dim, hidden_dim) if simba else MLPBlock(input_dim, hidden_dim)


def count(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


# (OS, R, R-star bypass) of each variant, from the paper's variant names; replay rules add no parameters
PARTS = {"sac": (False, False, False), "sac+os": (True, False, False), "sac+r": (False, True, False),
         "sac+os+r": (True, True, False), "sac+os+rstar": (True, True, True), "roser": (True, True, True)}


def paper_counts(name: str, obs: int, act: int) -> dict[str, int]:
    """Counts of the paper's networks for variant ``name``."""
    simba, rep, bypass = PARTS[name]
    zs, za, zsa, hidden = 512, 256, 512, 512
    actor_in = (zs + (obs if bypass else 0)) if rep else obs
    critic_in = (zsa + (obs + act if bypass else 0)) if rep else obs + act
    actor = count(trunk(simba, 1, actor_in, 128)) + 2 * count(nn.Linear(128, act))  # mean and log-std heads
    critic = 2 * (count(trunk(simba, 2, critic_in, 512)) + count(nn.Linear(512, 1)))  # clipped double Q
    out = {"actor": actor, "critic": critic}
    if rep:
        out["encoder"] = count(ROSEREncoder(obs, hidden, act, zs, za, zsa, 65, 1, simba))
    return out


@pytest.mark.parametrize("name, task", [(n, "dmc:dog-run") for n in PARTS] + [("roser", "dmc:humanoid-run")])
def test_built_networks_have_the_papers_parameter_counts(name, task):
    obs, act = PAPER_TASKS[task]
    cfg = preset(name, "paper", env=task)
    built = Agent(cfg, obs, act, 0.99, torch.device("cpu")).parameter_counts()
    assert built == paper_counts(name, obs, act)


def test_the_count_is_sensitive_to_each_architectural_choice():
    """The independent count is not vacuous: one residual block fewer, or no bypass, changes it."""
    obs, act = PAPER_TASKS["dmc:dog-run"]
    assert paper_counts("sac+os", obs, act)["critic"] != paper_counts("sac", obs, act)["critic"]
    assert paper_counts("sac+os+rstar", obs, act)["actor"] - paper_counts("sac+os+r", obs, act)["actor"] == obs * 128
    built = Agent(preset("sac+os", "paper", env="dmc:dog-run", critic_blocks=1), obs, act, 0.99,
                  torch.device("cpu")).parameter_counts()
    assert built["critic"] != paper_counts("sac+os", obs, act)["critic"]
