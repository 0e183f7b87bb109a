"""A target over REDQ's subset M evaluates the M target critics alone, and gives what the
N critics' outputs at those members give (eager modules and the captured update's ParamNets)."""

import pytest
import torch

from shared.rl.agents import make_agent
from shared.rl.agents.step import ModuleNets, ParamNets
from shared.rl.config import agent_config

OBS, ACT, B = 7, 2, 5


@pytest.mark.parametrize("name", ["dredq", "redq"])
def test_the_subsets_target_critics_equal_the_ensembles_at_those_members(name):
    agent = make_agent(agent_config(name, "small", n_critics=4, target_subset=2), OBS, ACT, 0)
    obs, act = torch.randn(B, OBS), torch.rand(B, ACT) * 2 - 1
    args = (obs, act, torch.rand(B, 3)) if name == "dredq" else (obs, act)  # IQN: fractions τ
    params = {net: dict(agent.nets[net].named_parameters()) for net in agent.nets}
    with torch.no_grad():
        every = agent.critic_target(*args)  # (N, B[, H])
        for nets in (ModuleNets(agent), ParamNets(agent, params)):
            for members in (torch.tensor([3, 1]), torch.tensor([2, 0, 3, 1])):
                some = nets.critic_target(*args, members=members)
                assert some.shape == (len(members), *every.shape[1:])
                if len(members) < 4:
                    torch.testing.assert_close(some, every[members])
                else:  # all N: the ensemble as it is (its min does not depend on the order)
                    torch.testing.assert_close(some, every)
    # the module itself is untouched: all four members are still there
    assert agent.critic_target(*args).shape == every.shape
