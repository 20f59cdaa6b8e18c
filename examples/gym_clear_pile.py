"""Clear one pile episode through the Gymnasium API, the antipodal detector as the agent."""

import gymnasium
import numpy as np

import hggd_sim.env  # noqa: F401  (registers hggd_sim/Pile-v0 and hggd_sim/Packed-v0)
from hggd_sim.detectors.registry import load_policy, make_detector
from hggd_sim.env import observation_from

env = gymnasium.make("hggd_sim/Pile-v0")
detector = make_detector(load_policy("antipodal"))
rng = np.random.default_rng(0)
obs, info = env.reset(seed=0)
outcomes, done = [], False
while not done:
    grasps = detector.detect(observation_from(obs), rng)  # a ranked batch; an (8,) vector also works
    obs, reward, terminated, truncated, info = env.step(grasps)
    outcomes.append(info["outcome"])
    done = terminated or truncated
rate = outcomes.count("success") / len(outcomes)
print(f"{len(outcomes)} attempts, success rate {rate:.0%}, episode ended: {info['end_reason']}")
env.close()
