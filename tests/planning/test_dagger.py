"""DAgger's pieces: the actor fit shared with the clone (planning.pretrain.fit_actor)."""

import numpy as np

from manway.planning.dagger import make_policy
from manway.planning.env import GOAL_OBS_DIM, EnvConfig
from manway.planning.pretrain import fit_actor


def test_the_shared_actor_fit_learns_labelled_actions_and_keeps_the_critic():
    import torch

    policy = make_policy(EnvConfig(observation="goal"), (32, 32))
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(512, GOAL_OBS_DIM)).astype(np.float32)
    act = np.tanh(obs[:, :6]).astype(np.float32)  # a smooth labelling to learn
    critic = {k: v.clone() for k, v in policy.state_dict().items() if "value" in k}

    def mse():
        with torch.no_grad():
            mean = policy.action_net(policy.mlp_extractor.forward_actor(torch.as_tensor(obs)))
        return float(torch.mean((mean - torch.as_tensor(act)) ** 2))

    before = mse()
    loss = fit_actor(policy, obs, act, steps=300, lr=3e-3, rng=rng, batch=128)
    assert mse() < 0.5 * before and np.isfinite(loss)
    assert all(torch.equal(v, policy.state_dict()[k]) for k, v in critic.items())  # the actor only
