"""The runtimes that can run the renderer's march, and how one is chosen.

A backend turns the inputs of one chunk of rays (:class:`~arm_nbv.nn.march.MarchInputs`
against a :class:`~arm_nbv.nn.march.FeatureTable`) into ``mu``, ``logvar`` and ``t``
(:meth:`UncertaintyNetwork.forward`'s outputs). The encoder always runs in torch: it runs
once per image, a small share of the time.

======================  ==============================================================
``eager``               :meth:`UncertaintyNetwork.forward`, torch float32: the reference
``torch``               :class:`~arm_nbv.nn.march.Marcher` (valid pairs only), torch float32
``torch-compile``       the same traced by ``torch.compile`` (inductor)
``onnxruntime``         the dense Marcher exported to ONNX, ONNX Runtime float32
``openvino``            the same ONNX graph, OpenVINO float32
``openvino-bf16``       OpenVINO with bfloat16 inference precision (where the CPU has it)
======================  ==============================================================

``auto`` (the default) is the first of :data:`PREFERENCE` that is installed: the order is
the one ``arm-nbv bench render --backends`` measured, each entry agreeing with ``eager``
to 1e-3 per pixel in colour and uncertainty and ranking views with Spearman ≥ 0.99
(``tests/test_backends.py`` checks both for every installed backend). The environment
variable ``ARM_NBV_BACKEND`` names another default, for the commands (``arm-nbv run``,
``arm-nbv eval``) that build their renderer themselves.
"""

from __future__ import annotations

import importlib.util
import logging
import os
import tempfile

import torch

from ..errors import ArmNbvError
from .march import FeatureTable, MarchInputs, Marcher
from .network import UncertaintyNetwork

log = logging.getLogger(__name__)

__all__ = ["BACKENDS", "MASKED", "PREFERENCE", "Backend", "UnknownBackendError", "installed_backends", "make_backend",
           "require_masks", "resolve_backend"]

BACKENDS = ("eager", "torch", "torch-compile", "onnxruntime", "openvino", "openvino-bf16")
"""Every backend arm-nbv knows, installed or not."""

MASKED = ("eager", "torch", "torch-compile")
"""The backends that leave the references' hidden pixels out (:meth:`Renderer.encode`'s ``hidden``)."""

PREFERENCE = ("torch",)
"""``auto``'s order, fastest first among those that agree with ``eager`` (see the module docstring)."""

_REQUIRES = {"onnxruntime": ("onnxruntime", "onnx"), "openvino": ("openvino", "onnx"),
             "openvino-bf16": ("openvino", "onnx")}


class UnknownBackendError(ArmNbvError, ValueError):
    """A backend that arm-nbv does not know, or whose runtime is not installed.

    Attributes:
        name: The backend asked for.
        installed: The backends that can run here.
    """

    def __init__(self, name: str, installed: list[str], missing: str | None = None):
        self.name = name
        self.installed = installed
        why = (f"needs the Python package '{missing}' (pip install \"arm-nbv[runtimes]\")" if missing
               else f"is not one of {', '.join(BACKENDS)}")
        super().__init__(f"backend '{name}' {why}; installed: auto, {', '.join(installed)}")


def _missing(name: str) -> str | None:
    for module in _REQUIRES.get(name, ()):
        if importlib.util.find_spec(module) is None:
            return module
    return None


def installed_backends() -> list[str]:
    """The backends whose runtime is importable here, in :data:`BACKENDS` order."""
    return [b for b in BACKENDS if _missing(b) is None]


def require_masks(name: str, asked_by: str = "masked references") -> None:
    """Raise :class:`ArmNbvError` unless backend ``name`` leaves the references' hidden
    pixels out (:data:`MASKED`); ``asked_by`` names what wants them in the message."""
    if name not in MASKED:
        raise ArmNbvError(f"{asked_by}: backend '{name}' cannot leave out the references' hidden pixels (the arm); "
                          f"use backend 'torch' or 'eager', or no masks")


def resolve_backend(name: str | None) -> str:
    """The backend ``name`` stands for (``None`` / ``auto``: ``$ARM_NBV_BACKEND`` when set, else
    the first installed of :data:`PREFERENCE`).

    Raises:
        UnknownBackendError: ``name`` is unknown or not installed.
    """
    if name is None or name == "auto":
        chosen = os.environ.get("ARM_NBV_BACKEND", "auto").strip()
        if chosen not in ("", "auto"):
            return resolve_backend(chosen)
        installed = installed_backends()
        return next((b for b in PREFERENCE if b in installed), "eager")
    if name not in BACKENDS:
        raise UnknownBackendError(str(name), installed_backends())
    missing = _missing(name)
    if missing is not None:
        raise UnknownBackendError(name, installed_backends(), missing)
    return name


class Backend:
    """Runs the march of one model (and one step count) in one runtime.

    Call :meth:`march` with a chunk's inputs; the first call of a traced backend exports
    or compiles the graph (seconds), later calls reuse it.
    """

    def __init__(self, name: str, model: UncertaintyNetwork):
        self.name = resolve_backend(name)
        self.model = model
        self._runs: dict[int, object] = {}

    @property
    def uses_references(self) -> bool:
        """True for ``eager``: it reads :class:`References` (maps gathered per pair), not a table."""
        return self.name == "eager"

    def check_masks(self) -> None:
        """Raise :class:`ArmNbvError` unless this backend takes hidden pixels (:func:`require_masks`)."""
        require_masks(self.name)

    def march(self, inputs: MarchInputs, table: FeatureTable, steps: int) -> tuple[torch.Tensor, ...]:
        """``mu (V, R, 3)``, ``logvar (V, R, 3)``, ``t (V, R)`` of the chunk's rays."""
        if table.hidden is not None:
            self.check_masks()
        run = self._runs.get(steps)
        if run is None:
            run = self._runs[steps] = self._build(steps, table)
        return run(inputs, table)

    def _build(self, steps: int, table: FeatureTable):
        if self.name == "torch":
            marcher = Marcher(self.model, steps)
            return lambda i, tb: marcher(*i.as_tuple(), tb.features, tb.rgb, tb.image_size, tb.feature_size,
                                         tb.hidden)
        if self.name == "torch-compile":
            marcher = Marcher(self.model, steps)
            compiled = torch.compile(marcher, dynamic=True)
            return lambda i, tb: compiled(*i.as_tuple(), tb.features, tb.rgb, tb.image_size, tb.feature_size,
                                          tb.hidden)
        return _exported(self.name, Marcher(self.model, steps, bag=False), table)


class _DenseGraph(torch.nn.Module):
    """The dense :class:`Marcher` with the table's sizes fixed: tensors in, tensors out."""

    def __init__(self, marcher: Marcher, table: FeatureTable):
        super().__init__()
        self.marcher = marcher
        self.image_size, self.feature_size = table.image_size, table.feature_size

    def forward(self, origins, directions, rotation, translation, intrinsics, mask, index, features, rgb):
        return self.marcher(origins, directions, rotation, translation, intrinsics, mask, index, features, rgb,
                            self.image_size, self.feature_size)


_INPUTS = ("origins", "directions", "rotation", "translation", "intrinsics", "mask", "index", "features", "rgb")


def _example(model: UncertaintyNetwork, table: FeatureTable):
    V, K, R = 2, 2, 8
    g = torch.Generator().manual_seed(0)
    o = torch.randn(V, R, 3, generator=g) * 0.1 + torch.tensor([0.0, 0.0, -1.0])
    d = torch.nn.functional.normalize(torch.randn(V, R, 3, generator=g) * 0.1 + torch.tensor([0.0, 0.0, 1.0]), dim=-1)
    rot = torch.eye(3).expand(V, K, 3, 3).contiguous()
    trans = torch.tensor([0.0, 0.0, 1.0]).expand(V, K, 3).contiguous()
    h, w = table.image_size
    intr = torch.tensor([w * 1.0, h * 1.0, w / 2, h / 2]).expand(V, K, 4).contiguous()
    mask = torch.ones(V, K, dtype=torch.bool)
    index = torch.zeros(V, K, dtype=torch.long)
    return (o, d, rot, trans, intr, mask, index, table.features, table.rgb)


def _exported(name: str, marcher: Marcher, table: FeatureTable):
    """The dense march exported to ONNX and loaded into ``name``'s runtime."""
    graph = _DenseGraph(marcher, table).eval()
    threads = torch.get_num_threads()
    with tempfile.TemporaryDirectory(prefix="arm-nbv-onnx-") as tmp:
        path = os.path.join(tmp, "march.onnx")
        dynamic = {"origins": {0: "V", 1: "R"}, "directions": {0: "V", 1: "R"}, "rotation": {0: "V", 1: "K"},
                   "translation": {0: "V", 1: "K"}, "intrinsics": {0: "V", 1: "K"}, "mask": {0: "V", 1: "K"},
                   "index": {0: "V", 1: "K"}, "features": {0: "T"}, "rgb": {0: "Tc"}}
        with torch.no_grad():
            torch.onnx.export(graph, _example(marcher.model, table), path, input_names=list(_INPUTS),
                              output_names=["mu", "logvar", "t"], dynamic_axes=dynamic, opset_version=17,
                              dynamo=False)
        if name == "onnxruntime":
            import onnxruntime as ort

            opts = ort.SessionOptions()
            opts.intra_op_num_threads = threads
            opts.inter_op_num_threads = 1
            opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
            session = ort.InferenceSession(path, opts, providers=["CPUExecutionProvider"])

            def run(inputs: MarchInputs, tb: FeatureTable):
                feeds = {k: v.numpy() for k, v in zip(_INPUTS, (*inputs.as_tuple(), tb.features, tb.rgb))}
                return tuple(torch.from_numpy(x) for x in session.run(None, feeds))

            return run
        import openvino as ov

        core = ov.Core()
        config = {"INFERENCE_NUM_THREADS": threads, "NUM_STREAMS": 1, "PERFORMANCE_HINT": "LATENCY",
                  "INFERENCE_PRECISION_HINT": "bf16" if name == "openvino-bf16" else "f32"}
        compiled = core.compile_model(core.read_model(path), "CPU", config)
        request = compiled.create_infer_request()

    def run(inputs: MarchInputs, tb: FeatureTable):
        feeds = [v.numpy() for v in (*inputs.as_tuple(), tb.features, tb.rgb)]
        out = request.infer(feeds)
        return tuple(torch.from_numpy(out[compiled.output(i)].copy()) for i in range(3))

    return run
