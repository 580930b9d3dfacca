#!/usr/bin/env python3
"""A PNG strip of evenly spaced frames of a video (.gif or .mp4), each labelled with its time in the episode: a
still of an evaluate.py --video for a report or a README, where the video itself would be too large to commit.

    python experiments/montage.py hc.gif --frames 5 --out hc_frames.png
"""

from __future__ import annotations

import argparse
import os
import sys


def fail(message: str):
    sys.stderr.write(f"montage.py: error: {message}\n")
    raise SystemExit(2)


class Parser(argparse.ArgumentParser):
    def error(self, message):
        fail(message)


def read_frames(path: str):
    """(frames as uint8 [H, W, 3] arrays, the time in seconds at which each is shown). A GIF's times come from its
    frames' delays (Pillow merges identical consecutive frames into one longer one); an MP4's from its frame rate."""
    import numpy as np

    if path.lower().endswith(".gif"):
        from PIL import Image, ImageSequence

        frames, times, clock = [], [], 0.0
        with Image.open(path) as gif:
            for frame in ImageSequence.Iterator(gif):
                frames.append(np.asarray(frame.convert("RGB")))
                times.append(clock)
                clock += frame.info.get("duration", 0) / 1000.0
        return frames, times
    import imageio.v2 as imageio

    reader = imageio.get_reader(path)
    fps = reader.get_meta_data().get("fps", 1.0)
    frames = [np.asarray(frame)[..., :3] for frame in reader]
    reader.close()
    return frames, [i / fps for i in range(len(frames))]


def main(argv=None) -> int:
    parser = Parser(description=" ".join(__doc__.split("\n\n")[0].split()))
    parser.add_argument("video", help="a .gif or .mp4 (evaluate.py --video)")
    parser.add_argument("--frames", type=int, default=5, help="how many frames, evenly spaced from first to last")
    parser.add_argument("--title", default=None, help="a title above the strip")
    parser.add_argument("--out", required=True, help="PNG file to write")
    args = parser.parse_args(argv)
    if not os.path.isfile(args.video):
        fail(f"{args.video!r} is not a file")
    if not args.video.lower().endswith((".gif", ".mp4")):
        fail(f"{args.video!r}: expected a .gif or .mp4")
    if args.frames < 1:
        fail("--frames must be at least 1")
    if os.path.exists(args.out):
        fail(f"--out {args.out!r} already exists; choose a new file")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    frames, times = read_frames(args.video)
    picks = np.unique(np.linspace(0, len(frames) - 1, args.frames).round().astype(int))
    height, width = frames[0].shape[:2]
    fig, axes = plt.subplots(1, len(picks), figsize=(2.2 * len(picks) * width / height, 2.4), squeeze=False)
    for ax, index in zip(axes[0], picks):
        ax.imshow(frames[index])
        ax.set_title(f"t = {times[index]:.1f} s", fontsize=9)
        ax.axis("off")
    if args.title:
        fig.suptitle(args.title, fontsize=10)
    fig.tight_layout()
    fig.savefig(args.out, dpi=110)
    plt.close(fig)
    print(f"montage.py: wrote {args.out} ({len(picks)} of {len(frames)} frames)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
