"""How this process runs trained networks on a CPU for planning.

Two costs of PyTorch's eager CPU path on the planner's batches (1,000 patches of 32 x 32;
measured by `benchmarks/inference_backends.py`, numbers in docs/speed.md):

* **Freed memory.** A GQN pass allocates and frees activations of up to 16 MB. glibc serves blocks
  that large by ``mmap`` and hands them back on free, so every pass faulted its memory in anew.
  :func:`keep_freed_memory` keeps freed blocks in the heap (the process's resident memory stays at
  its peak); the numbers computed do not change.
* **The kernels.** ONNX Runtime runs the same network several times faster than eager PyTorch here
  (its convolutions on one-channel inputs, fused activations and an arena allocator). :func:`compile_for_inference`
  gives a loaded network an ONNX Runtime session, exported once per network and cached under
  ``$ASMGRASP_CACHE/onnx`` by the digest of its weights; each new session is checked against
  PyTorch on random inputs before use. Outputs differ from PyTorch's by float rounding (about
  1e-6 of a logit); training and the datasets' GDN estimates stay on PyTorch.

Only networks frozen for inference are compiled (:func:`asmgrasp.models.io.load_models` does it);
:func:`forward` runs a network's session when it has one and gradients are off, else the network.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import hashlib
import io
import json
import os
import tempfile
import threading
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import torch

from asmgrasp.models.nets import GraspNet

#: mallopt's parameters (glibc's malloc.h): M_TRIM_THRESHOLD, M_MMAP_THRESHOLD.
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3
#: Blocks up to this are served from the heap (glibc's largest mmap threshold on 64-bit: 32 MiB).
MMAP_THRESHOLD = 32 << 20
#: The heap's free top is handed back to the kernel only beyond this.
TRIM_THRESHOLD = 1 << 30
#: The ONNX opset of every export (the sessions' and :mod:`asmgrasp.models.export`'s files).
OPSET = 17
#: A session's outputs may differ from PyTorch's by at most this (relative to the outputs' scale).
TOLERANCE = 1e-4

_tuned = False
_lock = threading.Lock()


def keep_freed_memory() -> bool:
    """Tell glibc's allocator to keep freed network buffers for the next pass (once per process).
    False where the C library is not glibc (nothing changes there)."""
    global _tuned
    if _tuned:
        return True
    try:
        mallopt = ctypes.CDLL(ctypes.util.find_library("c")).mallopt
    except (OSError, AttributeError, TypeError):
        return False
    _tuned = bool(mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD)) and bool(mallopt(_M_TRIM_THRESHOLD, TRIM_THRESHOLD))
    return _tuned


class Session:
    """An ONNX Runtime session of one network, built on first use (export or cache, then checked)."""

    def __init__(self, net: GraspNet, cache: Path | None) -> None:
        self.net = net
        self.cache = cache
        self._session: Any = None

    def __getstate__(self) -> dict[str, Any]:  # a copy (or a worker's) builds its own session
        return {**self.__dict__, "_session": None}

    @property
    def built(self) -> bool:
        """Whether the session is there (or was found unavailable: PyTorch runs the network)."""
        return self._session is not None

    def build(self) -> None:
        """Build the session now (once; what the first call would do): a service pays it at its start."""
        if self._session is None:
            with _lock:
                if self._session is None:
                    self._session = self._build()

    def __call__(self, patch: torch.Tensor, vector: torch.Tensor) -> torch.Tensor:
        self.build()
        if self._session is False:  # no ONNX Runtime here: PyTorch's own kernels
            return self.net(patch, vector)
        feeds = {"patch": patch.float().contiguous().numpy(), "vector": vector.float().contiguous().numpy()}
        return torch.from_numpy(self._session.run(None, feeds)[0])

    def _build(self) -> Any:
        """A checked session: from the cached export where one is there and passes, else exported anew."""
        path = None if self.cache is None else self.cache / f"{weights_digest(self.net)}.onnx"
        if path is not None and path.is_file():
            try:
                return self._session_of(path.read_bytes())
            except Exception:  # a damaged or stale cache entry: export again (and replace it)
                pass
        try:
            data = export_bytes(self.net)
            session = self._session_of(data)
        except ImportError:  # onnx or onnxruntime missing (an install without them): run on PyTorch
            return False
        if path is not None:
            _write_quietly(path, data)
        return session

    def _session_of(self, data: bytes) -> Any:
        import onnxruntime as ort

        options = ort.SessionOptions()
        options.intra_op_num_threads = torch.get_num_threads()  # as PyTorch's pool (an evaluation's worker: one)
        options.inter_op_num_threads = 1
        options.add_session_config_entry("session.intra_op.allow_spinning", "0")  # no busy-wait between plans
        session = ort.InferenceSession(data, options, providers=["CPUExecutionProvider"])
        self._check(session)
        return session

    def _check(self, session: Any) -> None:
        c = self.net.config
        g = torch.Generator().manual_seed(0)
        patch, vector = torch.randn(8, c.in_channels, 32, 32, generator=g) * 0.02, torch.randn(8, c.vector, generator=g) * 0.02
        with torch.no_grad():
            want = self.net(patch, vector).numpy()
        got = session.run(None, {"patch": patch.numpy(), "vector": vector.numpy()})[0]
        scale = max(1.0, float(np.abs(want).max()))
        if got.shape != want.shape or float(np.abs(got - want).max()) > TOLERANCE * scale:
            raise RuntimeError(f"ONNX Runtime differs from PyTorch on the {c.kind} network")


def export_bytes(net: GraspNet) -> bytes:
    """The network as ONNX (a dynamic batch axis; inputs ``patch`` and ``vector``, output ``out``):
    the planner's sessions and ``asmgrasp export``'s files alike."""
    c = net.config
    buf = io.BytesIO()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the TorchScript exporter's deprecation notices
        torch.onnx.export(
            net,
            (torch.zeros(2, c.in_channels, 32, 32), torch.zeros(2, c.vector)),
            buf,  # type: ignore[arg-type]  # a file object is accepted
            input_names=["patch", "vector"],
            output_names=["out"],
            dynamic_axes={"patch": {0: "batch"}, "vector": {0: "batch"}, "out": {0: "batch"}},
            opset_version=OPSET,
            dynamo=False,
        )
    return buf.getvalue()


def weights_digest(net: GraspNet) -> str:
    """SHA-256 (24 hex digits) of a network's config and weights and the exporter's version."""
    h = hashlib.sha256(json.dumps(net.config.to_json(), sort_keys=True, default=str).encode())
    h.update(f"{torch.__version__} opset {OPSET}".encode())
    for name, value in sorted(net.state_dict().items()):
        h.update(name.encode())
        h.update(value.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()[:24]


def compile_for_inference(net: GraspNet, cache: Path | None = None) -> GraspNet:
    """Give ``net`` an ONNX Runtime session for inference (built on first use; cached under
    ``cache``, default ``$ASMGRASP_CACHE/onnx``); returns ``net``. Its weights must not change after."""
    if cache is None:
        from asmgrasp.cad.cache import cache_root

        cache = cache_root() / "onnx"
    net.eval()
    net.inference = Session(net, cache)
    return net


def prepare(nets: Any) -> None:
    """Build the ONNX Runtime sessions of ``nets`` (networks compiled by :func:`compile_for_inference`)
    now, exported or read from the cache, so that no first plan waits for them (``asmgrasp serve``
    does this before it answers)."""
    for net in nets:
        session = getattr(net, "inference", None)
        if isinstance(session, Session):
            session.build()


def forward(net: Any, patch: torch.Tensor, vector: torch.Tensor) -> torch.Tensor:
    """``net(patch, vector)``, on its ONNX Runtime session where it has one and gradients are off."""
    session = getattr(net, "inference", None)
    if session is not None and not torch.is_grad_enabled():
        return session(patch, vector)
    return net(patch, vector)


def _write_quietly(path: Path, data: bytes) -> None:
    """Write ``path`` atomically; a cache that cannot be written is only slower (nothing raised)."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".part")
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, path)
    except OSError:
        pass
