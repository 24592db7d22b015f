"""CLIPSeg segmenter (torch + transformers; the `vlm` extra).

Loads a checkpoint with `from_pretrained` from a local folder or a hub id (in the field:
CIDAS/clipseg-rd64-refined). The standard Hugging Face call repeats the image once per prompt
through the vision encoder; here the image is encoded ONCE per frame and only the light
decoder runs per prompt, and prompt embeddings are cached per label set.

Calibration: logits become probabilities with a sigmoid per label (CLIPSeg is trained with a
per-prompt binary loss, so each label is an independent "is this X" probability). With a
`background_prompt`, the background's logit is added as one more prompt and a softmax across
all prompts at `temperature` makes the labels compete with each other and with the background
(probabilities then sum to at most 1).

Speed: the vision encoder runs only to the deepest layer the decoder reads and the decoder
skips the work the standard call repeats per prompt (`clipseg_fast`, exact). `dtype: int8`
runs that trunk in int8 through ONNX Runtime (`clipseg_onnx`), checked against fp32 by mask
agreement in the tests and the benchmark.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import numpy as np

from .segmenter import SegmenterError, check_frame


def _import_torch() -> tuple[Any, Any]:
    try:
        import torch
        import transformers
    except ImportError as e:  # pragma: no cover - depends on the install
        raise SegmenterError(
            "the clipseg backend needs the 'vlm' extra: "
            "pip install torch==2.13.0 && pip install -e '.[vlm]'"
        ) from e
    return torch, transformers


def cpu_has_fast_bf16() -> bool:
    """AVX512-BF16 or AMX: bf16 matrix products run natively (3x fp32 measured here)."""
    try:
        with open("/proc/cpuinfo", encoding="ascii", errors="ignore") as f:
            flags = f.read()
    except OSError:
        return False
    return "avx512_bf16" in flags or "amx_bf16" in flags


def resolve_dtype(dtype: str) -> str:
    """'auto' is bf16 where the CPU computes it natively, else fp32."""
    if dtype == "auto":
        return "bf16" if cpu_has_fast_bf16() else "fp32"
    return dtype


_IMAGES = {".png", ".jpg", ".jpeg"}


class ClipSegSegmenter:
    name = "clipseg"

    def __init__(
        self,
        model: str | Path,
        prompts: dict[str, str] | None = None,
        threads: int = 2,
        dtype: str = "auto",
        background_prompt: str | None = None,
        temperature: float = 1.0,
        onnx_cache_dir: Path | None = None,
        int8_calibration_dir: Path | None = None,
    ) -> None:
        torch, tf = _import_torch()
        self.torch = torch
        torch.set_num_threads(threads)
        self.dtype_name = resolve_dtype(dtype)
        torch_dtypes = {"fp32": torch.float32, "bf16": torch.bfloat16, "int8": torch.float32}
        self.dtype = torch_dtypes.get(self.dtype_name)
        if self.dtype is None:
            raise SegmenterError(f"dtype must be auto, fp32, bf16 or int8, got {dtype!r}")
        local = Path(model)
        if local.exists() and not (local / "config.json").exists():
            raise SegmenterError(f"model folder {local} has no config.json (incomplete download?)")
        try:
            self.processor = tf.CLIPSegProcessor.from_pretrained(str(model))
            # loaded in the target dtype: no fp32 copy first (halves the peak memory in bf16)
            self.model = tf.CLIPSegForImageSegmentation.from_pretrained(
                str(model), dtype=self.dtype
            )
        except (OSError, ValueError) as e:
            raise SegmenterError(f"cannot load CLIPSeg from {model!r}: {e}") from e
        self.model.eval().to(self.dtype)
        ip = self.processor.image_processor
        size = ip.size
        self.input_hw = (
            int(size.get("height", size.get("shortest_edge", 352))),
            int(size.get("width", size.get("shortest_edge", 352))),
        )
        self.mean = np.array(ip.image_mean, np.float32)
        self.std = np.array(ip.image_std, np.float32)
        self.prompts = dict(prompts or {})
        self.background_prompt = background_prompt
        self.temperature = temperature
        self._embeddings: dict[tuple[str, ...], Any] = {}
        from .clipseg_fast import VisionTrunk, decode

        self._decode = decode
        self.trunk: Any = VisionTrunk(self.model.clip.vision_model, self.model.extract_layers)
        self.onnx: Any = None
        if self.dtype_name == "int8":
            from .clipseg_onnx import OnnxClipSeg

            self.onnx = OnnxClipSeg(
                self.trunk,
                self.model.decoder,
                self.model.config.to_json_string(),
                self.input_hw,
                threads,
                self.calibration_pixels(int8_calibration_dir),
                str(model),
                onnx_cache_dir,
            )

    def calibration_pixels(self, folder: Path | None, limit: int = 16) -> list[np.ndarray]:
        """Pixel values of the int8 calibration frames: the images in `folder` (the camera's
        own frames: PNG or JPEG, the first `limit` by name), else 8 smooth synthetic ones."""
        if folder is None:
            rng = np.random.default_rng(0)
            h, w = self.input_hw
            frames = [
                cv2.GaussianBlur((rng.random((h, w, 3)) * 255).astype(np.uint8), (0, 0), 3)
                for _ in range(8)
            ]
        else:
            files = sorted(p for p in Path(folder).glob("*") if p.suffix.lower() in _IMAGES)
            if not files:
                raise SegmenterError(f"int8 calibration folder {folder} has no PNG or JPEG frames")
            frames = []
            for f in files[:limit]:
                img = cv2.imread(str(f), cv2.IMREAD_COLOR)
                if img is None:
                    raise SegmenterError(f"int8 calibration frame {f} cannot be read as an image")
                frames.append(img)
        return [self.pixel_values(f).float().numpy() for f in frames]

    def _prompt_texts(self, labels: tuple[str, ...]) -> list[str]:
        texts = [self.prompts.get(lab, lab.replace("_", " ")) for lab in labels]
        if self.background_prompt:
            texts.append(self.background_prompt)
        return texts

    def _embed(self, labels: tuple[str, ...]) -> Any:
        if labels not in self._embeddings:
            tok = self.processor.tokenizer(
                self._prompt_texts(labels), padding=True, return_tensors="pt"
            )
            with self.torch.inference_mode():
                out = self.model.clip.get_text_features(
                    input_ids=tok["input_ids"], attention_mask=tok["attention_mask"]
                )
            emb = getattr(out, "pooler_output", out)
            self._embeddings[labels] = emb.to(self.dtype)
        return self._embeddings[labels]

    def pixel_values(self, frame_bgr: np.ndarray) -> Any:
        """The processor's preprocessing (resize, RGB, normalise), done with OpenCV."""
        h, w = self.input_hw
        # PIL's bilinear (the processor's) ~ OpenCV linear when enlarging, area when shrinking
        shrink = frame_bgr.shape[0] > h or frame_bgr.shape[1] > w
        interp = cv2.INTER_AREA if shrink else cv2.INTER_LINEAR
        rgb = cv2.cvtColor(cv2.resize(frame_bgr, (w, h), interpolation=interp), cv2.COLOR_BGR2RGB)
        x = (rgb.astype(np.float32) / 255.0 - self.mean) / self.std
        return self.torch.from_numpy(np.ascontiguousarray(x.transpose(2, 0, 1)))[None].to(
            self.dtype
        )

    def _logits_tensor(self, frame_bgr: np.ndarray, labels: tuple[str, ...]) -> Any:
        torch = self.torch
        emb = self._embed(labels)
        pv = self.pixel_values(frame_bgr)
        if self.onnx is not None:
            return torch.from_numpy(self.onnx.logits(pv.numpy(), emb.float().numpy()))
        with torch.inference_mode():
            acts = [a.to(self.dtype) for a in self.trunk(pv)]
            lg = self._decode(self.model.decoder, acts, emb)
        return (lg[None] if lg.ndim == 2 else lg).float()

    def logits(self, frame_bgr: np.ndarray, labels: tuple[str, ...]) -> np.ndarray:
        """(n_prompts, h, w) logits at the model's resolution: one image encoding per frame."""
        out: np.ndarray = self._logits_tensor(check_frame(frame_bgr), tuple(labels)).numpy()
        return out

    def segment(self, frame_bgr: np.ndarray, labels: tuple[str, ...]) -> np.ndarray:
        frame = check_frame(frame_bgr)
        labels = tuple(labels)
        torch = self.torch
        with torch.inference_mode():
            lg = self._logits_tensor(frame, labels)
            if self.background_prompt:
                p = torch.softmax(lg / self.temperature, dim=0)[: len(labels)]
            else:
                p = torch.sigmoid(lg)
            probs = p.permute(1, 2, 0).contiguous().numpy()
        h, w = frame.shape[:2]
        if probs.shape[:2] != (h, w):
            probs = cv2.resize(probs, (w, h), interpolation=cv2.INTER_LINEAR)
            if probs.ndim == 2:
                probs = probs[:, :, None]
        return np.asarray(probs, np.float32)

    def segment_standard(self, frame_bgr: np.ndarray, labels: tuple[str, ...]) -> np.ndarray:
        """The standard Hugging Face call (image repeated per prompt): the reference for
        correctness and speed in the tests and the benchmark."""
        from PIL import Image

        rgb = cv2.cvtColor(check_frame(frame_bgr), cv2.COLOR_BGR2RGB)
        texts = self._prompt_texts(tuple(labels))
        inputs = self.processor(
            text=texts,
            images=[Image.fromarray(rgb)] * len(texts),
            padding=True,
            return_tensors="pt",
        )
        inputs["pixel_values"] = inputs["pixel_values"].to(self.dtype)
        with self.torch.inference_mode():
            lg = self.model(**inputs).logits
        if lg.ndim == 2:
            lg = lg[None]
        return lg.float().numpy()
