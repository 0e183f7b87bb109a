"""A target over REDQ's subset M evaluates the M target critics alone, and gives what the
N critics' outputs at those members give (eager modules and the captured update's ParamNets)."""

import torch

from shared.rl.agents import make_agent
from shared.rl.agents.step import ModuleNets, ParamNets
from shared.rl.config import agent_config

OBS, ACT, B = 7, 2, 5


def test_the_subsets_target_critics_equal_the_ensembles_at_those_members():
    agent = make_agent(agent_config("dredq", "small", n_critics=4, target_subset=2), OBS, ACT, 0)
    obs, act, taus = torch.randn(B, OBS), torch.rand(B, ACT) * 2 - 1, torch.rand(B, 3)
    members = torch.tensor([3, 1])
    params = {name: dict(agent.nets[name].named_parameters()) for name in agent.nets}
    with torch.no_grad():
        every = agent.critic_target(obs, act, taus)  # (N, B, H)
        for nets in (ModuleNets(agent), ParamNets(agent, params)):
            some = nets.critic_target(obs, act, taus, members=members)
            assert some.shape == (2, B, 3)
            torch.testing.assert_close(some, every[members])
    # the module itself is untouched: all four members are still there
    assert agent.critic_target(obs, act, taus).shape == (4, B, 3)
