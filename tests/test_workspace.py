"""Scratch buffers kept between frames: reused, grown, never leaking one frame into the next."""

from __future__ import annotations

import copy
import pickle

import numpy as np

from perception.segmentation import SupervoxelSegmenter
from perception.segmentation.synthetic import shelf_scene, two_boxes_scene
from perception.segmentation.workspace import Workspace


def test_buffers_are_aligned_reused_and_grown() -> None:
    ws = Workspace()
    a = ws.buffer("x", 1000)
    assert a.dtype == np.uint8 and a.shape == (1000,) and a.ctypes.data % 64 == 0
    b = ws.buffer("x", 600)
    assert b.ctypes.data == a.ctypes.data  # the same memory again
    c = ws.buffer("x", 5000)
    assert c.shape == (5000,) and c.ctypes.data % 64 == 0
    arr = ws.array("y", (7, 10), np.float64)
    assert arr.shape == (7, 10) and arr.dtype == np.float64 and arr.flags.c_contiguous
    assert ws.nbytes >= 5000 + 560
    assert ws.array("z", (0, 10), np.float64).shape == (0, 10)


def test_a_segmenter_reusing_its_buffers_gives_each_frame_what_a_fresh_one_gives() -> None:
    big = shelf_scene(np.random.default_rng(3))[:2]
    small = two_boxes_scene(np.random.default_rng(4))[:2]
    seg = SupervoxelSegmenter(seed_resolution=0.1)
    got = [seg.segment(p, c) for p, c in (big, small, big, small)]
    for (p, c), labels in zip((big, small, big, small), got, strict=True):
        assert np.array_equal(labels, SupervoxelSegmenter(seed_resolution=0.1).segment(p, c))


def test_copies_of_a_segmenter_start_with_empty_buffers() -> None:
    pts, cols = two_boxes_scene(np.random.default_rng(5))[:2]
    seg = SupervoxelSegmenter(seed_resolution=0.1)
    want = seg.segment(pts, cols)
    assert seg._workspace.nbytes > 0
    for other in (copy.deepcopy(seg), pickle.loads(pickle.dumps(seg))):
        assert other._workspace.nbytes == 0 and other._workspace.lock is not seg._workspace.lock
        assert np.array_equal(other.segment(pts, cols), want)
