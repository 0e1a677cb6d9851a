"""Reads a training run's TensorBoard event files with TensorBoard's own reader and checks them
against the run's metrics.jsonl: the same tags (`<kind>/<field>`), steps and values, and one
`val/predictions` image per validation pass.

usage: check_tensorboard.py RUN_DIR
"""

import json
import math
import struct
import sys
from pathlib import Path

from tensorboard.backend.event_processing.event_accumulator import EventAccumulator


def main(run: Path) -> None:
    expected: dict[str, list[tuple[int, float]]] = {}
    val_steps = []
    for line in (run / "metrics.jsonl").read_text().splitlines():
        if not line.strip():
            continue
        record = json.loads(line)
        kind = record["kind"]
        if kind == "val":
            val_steps.append(record["step"])
        for key, value in record.items():
            if key in ("kind", "step", "wall_time") or not isinstance(value, (int, float)):
                continue
            if isinstance(value, bool) or not math.isfinite(value):
                continue
            expected.setdefault(f"{kind}/{key}", []).append((record["step"], float(value)))
        assert record.get("wall_time", 0) > 1.6e9, f"{line}: wall_time missing or not a Unix time"

    acc = EventAccumulator(str(run / "tensorboard"), size_guidance={"scalars": 0, "images": 0})
    acc.Reload()
    tags = acc.Tags()
    assert sorted(tags["scalars"]) == sorted(expected), (sorted(tags["scalars"]), sorted(expected))
    scalars = 0
    for tag, points in expected.items():
        events = acc.Scalars(tag)
        got = [(e.step, e.value) for e in events]
        assert [s for s, _ in got] == [s for s, _ in points], (tag, got, points)
        for (_, a), (_, b) in zip(got, points):
            # TensorBoard stores simple values as float32.
            assert a == struct.unpack("f", struct.pack("f", b))[0], (tag, a, b)
        scalars += len(events)

    assert tags["images"] == ["val/predictions"], tags["images"]
    images = acc.Images("val/predictions")
    assert [i.step for i in images] == val_steps, ([i.step for i in images], val_steps)
    for i in images:
        assert i.encoded_image_string.startswith(b"\x89PNG\r\n\x1a\n")
        width, height = struct.unpack(">II", i.encoded_image_string[16:24])
        assert (width, height) == (i.width, i.height) and width > 0 and height > 0
    print(f"{scalars} scalars over {len(expected)} tags and {len(images)} images matched metrics.jsonl")


if __name__ == "__main__":
    main(Path(sys.argv[1]))
