"""hggd_sim from a script: one scene, one observation and its grasps, then a short run.

python examples/api_script.py [TASK] [POLICY] [OUT]   (default: packed antipodal api_run)
"""

import sys

import numpy as np

import hggd_sim

given = sys.argv[1:4]
task_name, policy_name, out = given + ["packed", "antipodal", "api_run"][len(given) :]
task, policy = hggd_sim.load_task(task_name), hggd_sim.load_policy(policy_name)
detector, rng = hggd_sim.make_detector(policy), np.random.default_rng(0)

scene = hggd_sim.build_scene(task.scene, seed=0)  # settled objects, robot at home
if detector.privileged:  # an oracle is handed the true scene
    detector.bind_scene(scene)
with hggd_sim.Observer(scene) as camera:
    obs = camera.observe(rng, segmentation=detector.privileged)
grasps = detector.detect(obs, rng)  # ranked best first, world frame
best = grasps.T_world_grasp[0, :3, 3].round(3) if len(grasps) else None
print(f"{len(scene.objects)} objects, {len(grasps)} grasps, the best at {best} (world, m)")

summary = hggd_sim.run(hggd_sim.RunRequest(task, policy, 1, 0, out), progress=False)
print(hggd_sim.format_summary(summary))
config, episodes, attempts = hggd_sim.read_finished(out)
print(f"{config.task}/{config.policy}: " + ", ".join(a.outcome.value for a in attempts))
