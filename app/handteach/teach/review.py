"""An operator's review of a demonstration, kept beside its recording.

The MCAP file is never rewritten: a tag (success or failure), a trim (the part to keep, in
seconds since the first step), a note and the log of replays live in ``NAME.review.json``
next to ``NAME.mcap``. Deleting the review gives back the recording exactly as it was made;
a trim only changes what replay and export take from it.
"""

from __future__ import annotations

import json
import os
import tempfile
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

Tag = Literal["success", "failure"]
TAGS: tuple[str, ...] = ("success", "failure")
REVIEW_SUFFIX = ".review.json"
MAX_NOTE_CHARS = 2000
MAX_REPLAYS_KEPT = 50


class ReviewError(ValueError):
    """A review value cannot be used; the message names it."""


@dataclass(frozen=True)
class EpisodeReview:
    tag: Tag | None = None
    trim_s: tuple[float, float] | None = None     # kept part [start, end], seconds since the first step
    note: str = ""
    replays: tuple[dict[str, Any], ...] = field(default_factory=tuple)   # newest last

    def with_tag(self, tag: str | None) -> EpisodeReview:
        if tag is not None and tag not in TAGS:
            raise ReviewError(f"tag must be success or failure, not '{tag}'")
        return replace(self, tag=tag)  # type: ignore[arg-type]

    def with_trim(self, start_s: float, end_s: float, duration_s: float) -> EpisodeReview:
        for label, value in (("start", start_s), ("end", end_s)):
            if not isinstance(value, (int, float)) or value != value or value in (float("inf"), float("-inf")):
                raise ReviewError(f"trim {label} must be a number of seconds, not {value}")
        if start_s < 0 or end_s > duration_s + 1e-9 or start_s >= end_s:
            raise ReviewError(f"trim {start_s:g}–{end_s:g} s does not fit the recording (0–{duration_s:.3f} s; "
                              "start before end)")
        if start_s <= 1e-9 and end_s >= duration_s - 1e-9:
            return replace(self, trim_s=None)     # the whole recording: no trim
        return replace(self, trim_s=(float(start_s), float(end_s)))

    def with_note(self, note: str) -> EpisodeReview:
        if len(note) > MAX_NOTE_CHARS:
            raise ReviewError(f"a note holds at most {MAX_NOTE_CHARS} characters, this one {len(note)}")
        return replace(self, note=note)

    def with_replay(self, record: dict[str, Any]) -> EpisodeReview:
        return replace(self, replays=(*self.replays, record)[-MAX_REPLAYS_KEPT:])

    def to_json(self) -> dict[str, Any]:
        return {"tag": self.tag, "trim_s": list(self.trim_s) if self.trim_s else None, "note": self.note,
                "replays": list(self.replays)}

    @classmethod
    def from_json(cls, raw: Any) -> EpisodeReview:
        if not isinstance(raw, dict):
            raise ReviewError("a review is a JSON object")
        tag = raw.get("tag")
        if tag is not None and tag not in TAGS:
            raise ReviewError(f"unknown tag '{tag}'")
        trim = raw.get("trim_s")
        if trim is not None:
            if not (isinstance(trim, list) and len(trim) == 2 and all(isinstance(v, (int, float)) for v in trim)
                    and trim[0] < trim[1]):
                raise ReviewError(f"trim_s must be [start, end] seconds, not {trim}")
            trim = (float(trim[0]), float(trim[1]))
        note = raw.get("note", "")
        replays = raw.get("replays", [])
        if not isinstance(note, str) or not isinstance(replays, list):
            raise ReviewError("note must be text and replays a list")
        return cls(tag, trim, note, tuple(r for r in replays if isinstance(r, dict)))


def review_path(recording: Path) -> Path:
    return recording.with_name(recording.stem + REVIEW_SUFFIX)


def read_review(recording: Path) -> EpisodeReview:
    """The review beside a recording; an absent one is empty, a damaged one an error naming it."""
    path = review_path(recording)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        return EpisodeReview()
    except OSError as exc:
        raise ReviewError(f"{path.name}: cannot read ({exc.strerror or exc})") from None
    try:
        return EpisodeReview.from_json(json.loads(text))
    except (json.JSONDecodeError, ReviewError) as exc:
        raise ReviewError(f"{path.name}: not a usable review ({exc})") from None


def write_review(recording: Path, review: EpisodeReview) -> Path:
    """Write atomically (a temporary file renamed over the old review): a crash keeps one or the other."""
    path = review_path(recording)
    fd, tmp = tempfile.mkstemp(prefix=".review-", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            json.dump(review.to_json(), f, indent=2)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path
