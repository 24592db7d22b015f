"""CLIPSeg through ONNX Runtime with an int8 vision trunk (`segmenter.dtype: int8`).

The trunk (`clipseg_fast.VisionTrunk`: the encoder up to the deepest extract layer) is
exported once to ONNX at the camera's input size and quantised to int8 with ONNX Runtime's
static quantisation: per-channel int8 weights, uint8 activations with ranges calibrated on
frames (the camera's own, from `segmenter.int8_calibration_dir`, else smooth synthetic
frames). Static ran the trunk in 73 ms against 102-136 ms for dynamic quantisation (which
quantises activations on every call) at the same error on this CPU. The decoder
(`clipseg_fast.decode`) is exported in fp32: int8 made it no faster and cost mask agreement
(0.98 against 0.99). Both files are cached on disk under a key of the checkpoint's weights,
the calibration frames and the versions that made them, so a restart loads them in about a
second.
"""

from __future__ import annotations

import contextlib
import hashlib
import logging
import os
import subprocess
import sys
import tempfile
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import torch

from .segmenter import SegmenterError


def default_cache_dir() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "safenav" / "clipseg-onnx"


def _import_ort() -> Any:
    try:
        import onnxruntime
        from onnxruntime import quantization  # noqa: F401  (checked here, used below)
    except ImportError as e:  # pragma: no cover - depends on the install
        raise SegmenterError(
            "segmenter.dtype int8 needs onnxruntime and onnx (the 'vlm' extra): "
            "pip install -e '.[vlm]'"
        ) from e
    return onnxruntime


def weights_key(
    modules: list[torch.nn.Module],
    config_json: str,
    input_hw: tuple[int, int],
    calibration: list[np.ndarray],
) -> str:
    """Weights (every tensor's bytes), config, input size, calibration frames and the
    exporting versions."""
    ort = _import_ort()
    h = hashlib.sha256()
    h.update(config_json.encode())
    h.update(f"{input_hw} torch {torch.__version__} ort {ort.__version__}".encode())
    for c in calibration:
        h.update(np.ascontiguousarray(c, np.float32).tobytes())
    for m in modules:
        for name, t in m.state_dict().items():
            h.update(name.encode())
            h.update(t.detach().float().contiguous().numpy().tobytes())
    return h.hexdigest()[:24]


class _Decoder(torch.nn.Module):
    """clipseg_fast.decode as a module with one input per activation (for the export)."""

    def __init__(self, decoder: Any) -> None:
        super().__init__()
        self.decoder = decoder

    def forward(self, *inputs: torch.Tensor) -> torch.Tensor:
        from .clipseg_fast import decode

        return decode(self.decoder, inputs[:-1], inputs[-1])


class OnnxClipSeg:
    """Trunk (int8 weights) and decoder (fp32) as two ONNX Runtime sessions:
    logits(pixel_values (1, 3, H, W), prompt embeddings (n, P)) -> (n, H, W).

    The files are looked up by the key of `trunk`/`decoder` (the loaded weights); when they
    are missing, a child process loads `model_source` and exports them."""

    def __init__(
        self,
        trunk: torch.nn.Module,
        decoder: torch.nn.Module,
        config_json: str,
        input_hw: tuple[int, int],
        threads: int,
        calibration: list[np.ndarray],
        model_source: str,
        cache_dir: Path | None = None,
    ) -> None:
        ort = _import_ort()
        if not calibration:
            raise SegmenterError("int8 calibration needs at least one frame")
        self.folder = Path(cache_dir or default_cache_dir())
        key = weights_key([trunk, decoder], config_json, input_hw, calibration)
        self.trunk_path = self.folder / f"trunk-{key}-int8.onnx"
        self.decoder_path = self.folder / f"decoder-{key}-fp32.onnx"
        self.built = not (self.trunk_path.exists() and self.decoder_path.exists())
        if self.built:
            try:
                self.folder.mkdir(parents=True, exist_ok=True)
            except OSError as e:
                raise SegmenterError(
                    f"cannot create the ONNX cache folder {self.folder}: {e}"
                ) from e
            self._build_in_child(model_source, input_hw, calibration)
        so = ort.SessionOptions()
        so.intra_op_num_threads = threads
        so.inter_op_num_threads = 1
        # no busy-waiting after a run: the next session needs the same cores right after
        so.add_session_config_entry("session.intra_op.allow_spinning", "0")
        self.trunk = self._session(ort, so, self.trunk_path)
        self.decoder = self._session(ort, so, self.decoder_path)

    @staticmethod
    def _session(ort: Any, so: Any, path: Path) -> Any:
        try:
            return ort.InferenceSession(str(path), so, providers=["CPUExecutionProvider"])
        except Exception as e:  # onnxruntime raises its own untyped errors
            raise SegmenterError(f"cannot load {path} (delete it to rebuild): {e}") from e

    def _build_in_child(
        self, model_source: str, input_hw: tuple[int, int], calibration: list[np.ndarray]
    ) -> None:
        """Export and quantise in a child process: its 2.5 GB peak (the real model) and the
        calibration session's threads end with it instead of staying in the agent."""
        with tempfile.TemporaryDirectory(dir=self.folder) as tmp:
            cal = Path(tmp) / "calibration.npy"
            np.save(cal, np.concatenate(calibration))
            args = [model_source, self.trunk_path, self.decoder_path, cal, *input_hw]
            proc = subprocess.run(
                [sys.executable, "-m", __name__, *map(str, args)],
                capture_output=True,
                text=True,
                check=False,
            )
        if proc.returncode != 0 or not (self.trunk_path.exists() and self.decoder_path.exists()):
            tail = proc.stderr.strip().splitlines()[-3:]
            raise SegmenterError(f"int8 export of {model_source!r} failed: {' | '.join(tail)}")

    def logits(self, pixel_values: np.ndarray, embeddings: np.ndarray) -> np.ndarray:
        pv = np.ascontiguousarray(pixel_values, np.float32)
        acts = self.trunk.run(None, {"pixel_values": pv})
        feed = {f"hidden_{i}": a for i, a in enumerate(acts)}
        feed["embeddings"] = np.ascontiguousarray(embeddings, np.float32)
        out: np.ndarray = self.decoder.run(None, feed)[0]
        return out


def _quantize_static(fp32: Path, int8: Path, calibration: list[np.ndarray]) -> None:
    from onnxruntime.quantization import (
        CalibrationDataReader,
        QuantFormat,
        QuantType,
        quantize_static,
    )
    from onnxruntime.quantization.shape_inference import quant_pre_process

    class Frames(CalibrationDataReader):
        def __init__(self) -> None:
            self.it = iter(
                [{"pixel_values": np.ascontiguousarray(c, np.float32)} for c in calibration]
            )

        def get_next(self) -> dict[str, np.ndarray] | None:
            return next(self.it, None)

    pre = fp32.with_name("trunk-pre.onnx")
    quant_pre_process(str(fp32), str(pre))
    quantize_static(
        str(pre),
        str(int8),
        Frames(),
        quant_format=QuantFormat.QOperator,
        per_channel=True,
        activation_type=QuantType.QUInt8,
        weight_type=QuantType.QInt8,
        op_types_to_quantize=["MatMul", "Gemm", "Conv"],
    )


@contextlib.contextmanager
def _quiet_export() -> Iterator[None]:
    """The tracer's constant-shape warnings (the input size is fixed on purpose) and the
    quantiser's advice on the root logger are not the operator's concern."""
    root = logging.getLogger()
    level = root.level
    root.setLevel(logging.ERROR)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            yield
    finally:
        root.setLevel(level)


def export_pair(
    trunk: torch.nn.Module,
    decoder: Any,
    input_hw: tuple[int, int],
    calibration: list[np.ndarray],
    trunk_path: Path,
    decoder_path: Path,
) -> None:
    """The int8 trunk and the fp32 decoder as ONNX files (written atomically)."""
    folder = trunk_path.parent
    with tempfile.TemporaryDirectory(dir=folder) as tmp, torch.no_grad(), _quiet_export():
        pv = torch.zeros(1, 3, *input_hw)
        acts = trunk(pv)
        names = [f"hidden_{i}" for i in range(len(acts))]
        fp32 = Path(tmp) / "trunk-fp32.onnx"
        torch.onnx.export(
            trunk, (pv,), str(fp32), input_names=["pixel_values"], output_names=names,
            opset_version=17, dynamo=False,
        )  # fmt: skip
        int8 = Path(tmp) / "trunk-int8.onnx"
        _quantize_static(fp32, int8, calibration)
        dec = Path(tmp) / "decoder.onnx"
        emb = torch.zeros(2, int(decoder.film_mul.in_features))
        torch.onnx.export(
            _Decoder(decoder), (*acts, emb), str(dec), input_names=[*names, "embeddings"],
            output_names=["logits"], opset_version=17, dynamo=False,
            dynamic_axes={"embeddings": {0: "prompts"}, "logits": {0: "prompts"}},
        )  # fmt: skip
        # atomic: a concurrent start never reads half a file
        os.replace(int8, trunk_path)
        os.replace(dec, decoder_path)


def _main(argv: list[str]) -> None:
    """Child process: python -m agent.perception.clipseg_onnx MODEL TRUNK DECODER CAL H W."""
    from transformers import CLIPSegForImageSegmentation

    from .clipseg_fast import VisionTrunk

    model, trunk_path, decoder_path, cal, h, w = argv
    torch.set_num_threads(max(1, os.cpu_count() or 1))
    m = CLIPSegForImageSegmentation.from_pretrained(model, dtype=torch.float32).eval()
    trunk = VisionTrunk(m.clip.vision_model, m.extract_layers)
    calibration = [c[None] for c in np.load(cal)]
    export_pair(
        trunk, m.decoder, (int(h), int(w)), calibration, Path(trunk_path), Path(decoder_path)
    )


if __name__ == "__main__":
    _main(sys.argv[1:])
