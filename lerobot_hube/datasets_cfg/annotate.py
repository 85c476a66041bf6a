"""Situation annotation: a full sentence per clip (the dataset's ``task``).

Annotators (chosen by the recipe's ``[annotator] type``):

* ``sentences`` - the source's hand-written situation sentences (HPose-mini), falling back to a
  template where a clip has none;
* ``source`` - the source's own captions (HumanML3D, KIT-ML, Motion-X texts), same fallback;
* ``template`` - a sentence built from the base label (``"You punch ... "``-style templates);
* ``llm`` - an OpenAI-compatible chat endpoint writes 2-3 situation sentences from the base label
  and a description of two key frames (first and middle), as in the HuBE paper; answers are cached
  per clip (JSON file per clip id and prompt hash) so a rebuild makes no request. Base URL, model and
  key come from the recipe or the environment (``HUBE_LLM_BASE_URL``, ``HUBE_LLM_MODEL``,
  ``HUBE_LLM_API_KEY``/``OPENAI_API_KEY``).
"""

from __future__ import annotations

import hashlib
import json
import os
import urllib.error
import urllib.request
from dataclasses import replace
from pathlib import Path

import numpy as np

from lerobot_hube.datasets_cfg.clips import Clip, DatasetError, to_episode_frame
from lerobot_hube.skeleton import KEYPOINT_INDEX

TEMPLATES = (
    "You {label} in front of a person who is watching you.",
    "Someone asks you to show them how to {label}, so you do it slowly for them.",
    "You are on your own in a room and you {label}.",
)


def _verb(label: str) -> str:
    return label.strip().rstrip(".").lower() or "move"


def template_sentences(label: str) -> tuple[str, ...]:
    """Three situation sentences from a base label (``"wave"`` -> ``"You wave in front of ..."``)."""
    return tuple(t.format(label=_verb(label)) for t in TEMPLATES)


def describe_frame(poses: np.ndarray, t: int) -> str:
    """One line describing the arms and head at frame ``t`` of (T, 11, 7) episode-frame poses."""
    p = poses[t]
    parts = []
    for side, name in (("l", "left"), ("r", "right")):
        sh, wr = p[KEYPOINT_INDEX[f"{side}_shoulder"], :3], p[KEYPOINT_INDEX[f"{side}_wrist"], :3]
        d = wr - sh
        height = "above the shoulder" if d[2] > 0.05 else ("at shoulder height" if d[2] > -0.15 else "low")
        reach = "forward" if d[0] > 0.2 else ("behind" if d[0] < -0.15 else "at the side")
        parts.append(
            f"{name} hand {height}, {reach} ({d[0]:+.2f} m forward, {d[2]:+.2f} m up from the shoulder)"
        )
    head = p[KEYPOINT_INDEX["head"], :3] - p[KEYPOINT_INDEX["pelvis"], :3]
    parts.append(f"head {head[2]:.2f} m above the pelvis")
    return "; ".join(parts)


def llm_prompt(clip: Clip) -> str:
    poses = to_episode_frame(clip.poses)
    mid = clip.num_frames // 2
    return (
        "You write situation descriptions for a humanoid robot's upper-body motion dataset. "
        f"Action label: '{clip.base_label}'. Duration {clip.duration_s:.1f} s. "
        f"Key frame 1 (start): {describe_frame(poses, 0)}. Key frame 2 (middle): {describe_frame(poses, mid)}. "
        "Write 3 different full sentences in the second person that describe a situation in which a person "
        "would make exactly this motion, in the style: 'You keep your left guard up and throw a fast right jab "
        "at a sparring partner in front of you.' Answer with a JSON list of 3 strings only."
    )


class LLMAnnotator:
    """OpenAI-compatible ``/chat/completions`` client with a per-clip answer cache."""

    def __init__(
        self,
        base_url: str | None = None,
        model: str | None = None,
        api_key: str | None = None,
        cache_dir: Path | None = None,
        timeout_s: float = 60.0,
    ):
        self.base_url = (base_url or os.environ.get("HUBE_LLM_BASE_URL", "")).rstrip("/")
        self.model = model or os.environ.get("HUBE_LLM_MODEL", "")
        self.api_key = api_key or os.environ.get("HUBE_LLM_API_KEY") or os.environ.get("OPENAI_API_KEY", "")
        if not self.base_url or not self.model:
            raise DatasetError(
                "the llm annotator needs a base URL and a model: set [annotator] base_url/model in the recipe "
                "or HUBE_LLM_BASE_URL / HUBE_LLM_MODEL (an OpenAI-compatible endpoint, e.g. http://localhost:8000/v1)"
            )
        self.cache_dir = (
            Path(cache_dir) if cache_dir else Path.home() / ".cache" / "lerobot_hube" / "annotations"
        )
        self.timeout_s = timeout_s
        self.requests = 0

    def _cache_path(self, clip: Clip, prompt: str) -> Path:
        key = hashlib.sha256(f"{self.model}\n{prompt}".encode()).hexdigest()[:16]
        safe = clip.clip_id.replace("/", "__").replace("#", "_")
        return self.cache_dir / f"{safe}.{key}.json"

    def sentences(self, clip: Clip) -> tuple[str, ...]:
        prompt = llm_prompt(clip)
        cache = self._cache_path(clip, prompt)
        if cache.is_file():
            return tuple(json.loads(cache.read_text())["sentences"])
        body = json.dumps(
            {"model": self.model, "messages": [{"role": "user", "content": prompt}], "temperature": 0.7}
        ).encode()
        headers = {"Content-Type": "application/json"}
        if self.api_key:
            headers["Authorization"] = f"Bearer {self.api_key}"
        req = urllib.request.Request(
            f"{self.base_url}/chat/completions", data=body, headers=headers, method="POST"
        )
        try:
            with urllib.request.urlopen(req, timeout=self.timeout_s) as resp:
                answer = json.loads(resp.read().decode())
        except (urllib.error.URLError, OSError, json.JSONDecodeError) as exc:
            raise DatasetError(
                f"llm annotator: request to {self.base_url}/chat/completions failed for clip {clip.clip_id}: {exc}"
            ) from exc
        self.requests += 1
        try:
            text = answer["choices"][0]["message"]["content"]
        except (KeyError, IndexError, TypeError) as exc:
            raise DatasetError(
                f"llm annotator: unexpected answer for clip {clip.clip_id} (no choices[0].message.content)"
            ) from exc
        sentences = _parse_sentences(text)
        if not sentences:
            raise DatasetError(
                f"llm annotator: no sentence in the answer for clip {clip.clip_id}: {text[:200]!r}"
            )
        cache.parent.mkdir(parents=True, exist_ok=True)
        cache.write_text(
            json.dumps(
                {"clip_id": clip.clip_id, "model": self.model, "prompt": prompt, "sentences": sentences},
                indent=1,
            )
        )
        return tuple(sentences)


def _parse_sentences(text: str) -> list[str]:
    text = text.strip()
    start, end = text.find("["), text.rfind("]")
    if start >= 0 and end > start:
        try:
            items = json.loads(text[start : end + 1])
            return [str(s).strip() for s in items if str(s).strip()]
        except json.JSONDecodeError:
            pass
    return [line.strip(" -*\t0123456789.").strip() for line in text.splitlines() if len(line.strip()) > 10]


def annotate(clips: list[Clip], config: dict | None = None) -> list[Clip]:
    """Clips with ``sentences`` filled in by the recipe's annotator (see the module docstring)."""
    config = dict(config or {})
    kind = config.get("type", "sentences")
    if kind in ("sentences", "source"):
        return [c if c.sentences else replace(c, sentences=template_sentences(c.base_label)) for c in clips]
    if kind == "template":
        return [replace(c, sentences=template_sentences(c.base_label)) for c in clips]
    if kind == "llm":
        llm = LLMAnnotator(
            config.get("base_url"),
            config.get("model"),
            config.get("api_key"),
            Path(config["cache_dir"]) if config.get("cache_dir") else None,
        )
        return [replace(c, sentences=llm.sentences(c)) for c in clips]
    raise DatasetError(f"unknown annotator type {kind!r}; use one of: sentences, source, template, llm")
