"""Reads every TensorBoard run under a log directory with TensorBoard's own reader and prints
them as JSON: {run: {"scalars": {tag: [[step, value], ...]}, "text": {tag: [text, ...]}}},
runs named by their path under the log directory."""

import json
import os
import sys

from tensorboard.backend.event_processing import event_accumulator
from tensorboard.util import tensor_util


def read(logdir):
    runs = {}
    for root, _dirs, files in os.walk(logdir):
        if not any("tfevents" in name for name in files):
            continue
        acc = event_accumulator.EventAccumulator(
            root,
            size_guidance={event_accumulator.SCALARS: 0, event_accumulator.TENSORS: 0},
        )
        acc.Reload()
        tags = acc.Tags()
        scalars = {
            tag: [[e.step, e.value] for e in acc.Scalars(tag)] for tag in tags["scalars"]
        }
        text = {
            tag: [
                tensor_util.make_ndarray(e.tensor_proto).item().decode("utf-8")
                for e in acc.Tensors(tag)
            ]
            for tag in tags["tensors"]
        }
        runs[os.path.relpath(root, logdir)] = {"scalars": scalars, "text": text}
    return runs


if __name__ == "__main__":
    json.dump(read(sys.argv[1]), sys.stdout)
