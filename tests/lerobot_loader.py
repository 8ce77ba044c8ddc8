"""Run under a Python that has lerobot: load an exported data set the way training does.

Usage: python lerobot_loader.py DATASET_DIR; prints one JSON line with what was read.
"""

import json
import os
import sys

os.environ.setdefault("HF_HUB_OFFLINE", "1")   # a format error must not turn into a download attempt

import importlib.metadata  # noqa: E402

from lerobot.datasets.lerobot_dataset import LeRobotDataset  # noqa: E402


def main(root: str) -> None:
    dataset = LeRobotDataset("handteach/demonstrations", root=root)
    picks = sorted({0, len(dataset) // 2, len(dataset) - 1})
    frames = []
    for i in picks:
        item = dataset[i]
        frame = {"index": int(item["index"]), "episode_index": int(item["episode_index"]),
                 "frame_index": int(item["frame_index"]), "timestamp": float(item["timestamp"]),
                 "state": [float(v) for v in item["observation.state"]], "task": item["task"]}
        for key in dataset.meta.video_keys:
            image = item[key]
            frame[key] = {"shape": list(image.shape), "min": float(image.min()), "max": float(image.max()),
                          "mean": float(image.mean())}
        frames.append(frame)
    print(json.dumps({"lerobot": importlib.metadata.version("lerobot"), "frames": len(dataset),
                      "episodes": dataset.num_episodes, "fps": dataset.fps,
                      "video_keys": list(dataset.meta.video_keys), "items": frames}))


if __name__ == "__main__":
    main(sys.argv[1])
