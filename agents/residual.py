"""Residual RL starts at the baseline: zero the policy's output layer.

In ``PDR-Track-v0`` the action is a residual force added to the baseline
controller's command, so action 0 *is* the baseline. SB3 initialises the last
layer of a policy with small random weights (PPO: orthogonal, gain 0.01; SAC,
TD3: PyTorch's default), so a fresh agent already perturbs the baseline by an
arbitrary state-dependent force and the first evaluations are worse than the
controller it should improve. :func:`zero_init_residual` sets that layer's
weights and bias to exactly zero, so the deterministic policy outputs exactly
zero residual for every observation until learning moves it (the gradient with
respect to the zeroed layer is not zero, so learning starts at once):

* PPO: ``policy.action_net`` (the mean of the Gaussian; ``log_std`` is kept, it
  sets the initial exploration noise, ``log_std_init`` in ``policy_kwargs``);
* SAC: ``actor.mu`` (the pre-tanh mean; the ``log_std`` layer is kept);
* TD3: the last ``nn.Linear`` of ``actor.mu`` (``mu[-2]``, before the tanh), and the
  target actor is made an exact copy, so the TD targets also start at the baseline.

It is applied right after a model is created, never when training resumes
from a saved model (``-i``), which would erase what was learnt.

The size of the residual is a hyperparameter of the task, not of the policy:
``residual_scale`` (newtons per unit of action, 10 N by default with a baseline)
is an environment keyword argument, set with ``--env-kwargs residual_scale:5.0``
or in the hyperparameter file under ``env_kwargs:`` as the zoo does.
"""

from __future__ import annotations

import torch as th
from stable_baselines3 import PPO, SAC, TD3
from stable_baselines3.common.base_class import BaseAlgorithm

__all__ = ["zero_init_residual", "output_layer"]


def _last_linear(module: th.nn.Module) -> th.nn.Linear:
    """``module`` itself if it is a Linear, else its last Linear submodule (e.g. ``mu[-2]`` before a Tanh)."""
    if isinstance(module, th.nn.Linear):
        return module
    linears = [m for m in module.modules() if isinstance(m, th.nn.Linear)]
    if not linears:
        raise TypeError(f"no nn.Linear layer in {module!r}")
    return linears[-1]


def output_layer(model: BaseAlgorithm) -> th.nn.Linear:
    """The layer whose output is the deterministic action (before any squashing)."""
    if isinstance(model, TD3):  # also DDPG, a TD3 subclass
        return _last_linear(model.actor.mu)
    if isinstance(model, SAC):
        return _last_linear(model.actor.mu)  # Linear, or Sequential(Linear, Hardtanh) with gSDE
    if isinstance(model, PPO) or hasattr(model.policy, "action_net"):
        return _last_linear(model.policy.action_net)
    raise TypeError(f"zero_init_residual: unsupported algorithm {type(model).__name__}")


@th.no_grad()
def zero_init_residual(model: BaseAlgorithm) -> None:
    """Zero the weights and bias of ``model``'s action output layer (in place); see the module docstring.

    After it, ``model.predict(obs, deterministic=True)`` is exactly zero for any
    ``obs`` (PPO: mean 0; SAC/TD3: ``tanh(0) = 0`` mapped back to the symmetric
    action box ``[-1, 1]`` is 0).
    """
    layer = output_layer(model)
    layer.weight.zero_()
    if layer.bias is not None:
        layer.bias.zero_()
    if isinstance(model, TD3):
        model.actor_target.load_state_dict(model.actor.state_dict())
