"""HGGD, heatmap-guided 6-DoF grasp detection (the seed paper), in PyTorch.

* :mod:`.model_config`: the model's numbers and the ablation switches;
* :mod:`.ghm`: the grasp heatmap model (RGB-D encoder-decoder, heatmap and grid heads);
* :mod:`.regions`: centre selection, region aggregation and semantic-to-point fusion;
* :mod:`.nmg`: the non-uniform multi-grasp generator (PointNet, anchors, anchor shifting);
* :mod:`.targets` and :mod:`.losses`: training targets from view labels, and the losses;
* :mod:`.model`: GHM + NMG together, checkpoints;
* :mod:`.train`: ``hggd-sim train``;
* :mod:`.train_config`: training files (``train/*.toml``), checked on load, and ``--set``;
* :mod:`.detector`: the ``hggd`` policy.

Nothing here (nor torch) is imported by the rest of the library unless a policy names
``hggd`` or ``heatmap-4dof``, or ``hggd-sim train`` runs.
"""
