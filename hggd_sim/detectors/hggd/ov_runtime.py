"""HGGD's GHM and NMG compiled by OpenVINO, for float32 inference on the CPU.

OpenVINO traces each module once (about a second each), folds its batch norms and fuses
bias and activation into the convolutions and matrix products. NMG keeps its region count
dynamic; GHM is compiled for the model's input size. Outputs equal the eager modules' within
float32 rounding (``tests/test_hggd_compute.py``). OpenVINO's model conversion would send
usage data to Intel unless told not to: ``OPENVINO_TELEMETRY_OPTOUT=1`` is set before it
loads.
"""

from __future__ import annotations

import os
import warnings

import numpy as np
import torch
from torch import Tensor

from hggd_sim.detectors.hggd.ghm import GHM
from hggd_sim.detectors.hggd.nmg import NMG


def _compile(module: torch.nn.Module, example: tuple, shapes: list | None, threads: int):
    """(compiled model, infer request) of ``module`` traced on ``example``."""
    os.environ.setdefault("OPENVINO_TELEMETRY_OPTOUT", "1")
    import openvino as ov

    was_training = module.training
    module.eval()
    try:
        # The trace warns where shapes become constants: the input size of GHM, which is
        # fixed, and NMG's per-region sizes, which are the model's own.
        with torch.no_grad(), warnings.catch_warnings():
            warnings.simplefilter("ignore", torch.jit.TracerWarning)
            warnings.filterwarnings("ignore", message=r".*torch\.jit\.trace", category=DeprecationWarning)
            kwargs = {"input": [ov.PartialShape(s) for s in shapes]} if shapes else {}
            model = ov.convert_model(module, example_input=example, **kwargs)
    finally:
        module.train(was_training)
    config = {"INFERENCE_NUM_THREADS": threads or torch.get_num_threads(), "INFERENCE_PRECISION_HINT": "f32"}
    compiled = ov.Core().compile_model(model, "CPU", config)
    return compiled, compiled.create_infer_request()


def _array(x: Tensor) -> np.ndarray:
    return np.ascontiguousarray(x.detach().to("cpu", torch.float32).numpy())


class OpenVinoNMG:
    """A callable with :meth:`NMG.forward`'s signature, run by OpenVINO's CPU plugin.

    Args:
        nmg: the trained generator (its weights are copied at compile time).
        threads: inference threads (0: torch's current intra-op thread count).
    """

    def __init__(self, nmg: NMG, threads: int = 0) -> None:
        n, c = nmg.config.group_points, nmg.config.feature_dim
        self.fusion = nmg.config.fusion
        if self.fusion:
            module: torch.nn.Module = nmg
            example: tuple = (torch.zeros(2, n, 3), torch.zeros(2, n, c), torch.zeros(2, 3))
            shapes = [[-1, n, 3], [-1, n, c], [-1, 3]]
        else:
            module = _WithoutSemantic(nmg).train(nmg.training)
            example, shapes = (torch.zeros(2, n, 3), torch.zeros(2, 3)), [[-1, n, 3], [-1, 3]]
        self._compiled, self._request = _compile(module, example, shapes, threads)

    def __call__(self, points: Tensor, semantic: Tensor | None, grasp2d: Tensor) -> tuple[Tensor, Tensor]:
        """Anchor logits (R, 49) and centre offsets (R, 49, 3), as :meth:`NMG.forward`."""
        feeds = [_array(points)] + ([_array(semantic)] if self.fusion else []) + [_array(grasp2d)]
        out = self._request.infer(feeds)
        logits, offsets = (out[o] for o in self._compiled.outputs)
        return torch.from_numpy(np.array(logits)), torch.from_numpy(np.array(offsets))


class _WithoutSemantic(torch.nn.Module):
    """NMG without fusion, as a module of two inputs (OpenVINO traces tensors only)."""

    def __init__(self, nmg: NMG) -> None:
        super().__init__()
        self.nmg = nmg

    def forward(self, points: Tensor, grasp2d: Tensor) -> tuple[Tensor, Tensor]:
        return self.nmg(points, None, grasp2d)


class OpenVinoGHM:
    """A callable with :meth:`GHM.forward`'s signature for one (1, 4, H, W) image.

    Args:
        ghm: the trained heatmap model (its weights are copied at compile time).
        threads: inference threads (0: torch's current intra-op thread count).
    """

    def __init__(self, ghm: GHM, threads: int = 0) -> None:
        example = torch.zeros(1, 4, ghm.config.height, ghm.config.width)
        self._compiled, self._request = _compile(ghm, (example,), None, threads)
        self._names = [o.get_any_name() for o in self._compiled.outputs]

    def __call__(self, x: Tensor) -> dict[str, Tensor]:
        """The heads of :meth:`GHM.forward` (``heatmap``, the four grid heads, ``features``)."""
        out = self._request.infer([_array(x)])
        return {
            name: torch.from_numpy(np.array(out[o])) for name, o in zip(self._names, self._compiled.outputs)
        }
