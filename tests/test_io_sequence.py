"""The dataset layer: a MOTChallenge sequence read once (seqinfo.ini), the frame source of files that
``pdnav track``/``eval``/``detect`` and ingest share, and the MOT detection reader and result writer."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from pdnav_core.errors import DataNotFoundError, InputError
from pdnav_core.io.frames import open_source
from pdnav_core.io.mot import read_detections, read_mot, write_mot_results
from pdnav_core.io.sequence import Sequence


def _sequence(tmp_path, n: int = 3, ini: str | None = "[Sequence]\nname=S1\nframeRate=14\nseqLength=3\n"
              "imWidth=8\nimHeight=6\nimExt=.jpg\n", ext: str = ".jpg"):
    seq = tmp_path / "S1"
    (seq / "img1").mkdir(parents=True)
    for i in range(1, n + 1):
        assert cv2.imwrite(str(seq / "img1" / f"{i:06d}{ext}"), np.full((6, 8, 3), 40 * i, np.uint8))
    if ini is not None:
        (seq / "seqinfo.ini").write_text(ini)
    return seq


def test_sequence_reads_seqinfo_once_and_falls_back_to_the_images(tmp_path):
    seq = Sequence.open(_sequence(tmp_path))
    assert (seq.name, seq.frame_rate, seq.length, seq.width, seq.height) == ("S1", 14.0, 3, 8, 6)
    assert seq.gt_path == tmp_path / "S1" / "gt" / "gt.txt" and seq.frame_count() == 3
    bare = Sequence.open(_sequence(tmp_path / "b", n=2, ini=None))
    assert (bare.name, bare.frame_rate, bare.length, bare.frame_count()) == ("S1", None, None, 2)
    partial = tmp_path / "p"
    partial.mkdir()
    (partial / "seqinfo.ini").write_text("[Sequence]\nname=P\nseqLength=5\n")
    assert Sequence.is_sequence(partial) and Sequence.open(partial).frame_count() == 5
    assert Sequence.open(partial).frame_rate is None
    (partial / "seqinfo.ini").write_text("[Sequence]\nframeRate=fast\n")
    with pytest.raises(InputError, match="seqinfo.ini"):
        Sequence.open(partial)
    with pytest.raises(DataNotFoundError):
        Sequence.open(tmp_path / "absent")
    assert not Sequence.is_sequence(tmp_path / "absent")


def test_frame_source_of_a_sequence_for_tracking_and_for_ingest(tmp_path):
    path = _sequence(tmp_path)
    source = open_source(path)
    assert source.fps == 14.0 and source.sequence is not None and len(source.files) == 3
    assert [f for f, _ in source.frames()] == [1, 2, 3]
    raw = list(source.images(raw_jpeg=True))  # JPEG files passed on untouched, sized by seqinfo.ini
    assert [r[1:] for r in raw] == [(8, 6)] * 3 and raw[0][0] == (path / "img1" / "000001.jpg").read_bytes()
    decoded = list(source.images())
    assert all(isinstance(im, np.ndarray) and im.shape == (6, 8, 3) for im in decoded)
    (path / "img1" / "000002.jpg").write_bytes(b"\xff\xd8 broken")
    got = list(open_source(path).images())  # an unreadable image is a value: the stream counts it and goes on
    assert isinstance(got[1], InputError) and "000002.jpg" in str(got[1]) and isinstance(got[2], np.ndarray)
    with pytest.raises(InputError, match="000002.jpg"):
        list(open_source(path).frames())
    png = open_source(_sequence(tmp_path / "png", ext=".png"))
    assert all(isinstance(im, np.ndarray) for im in png.images(raw_jpeg=True))  # not JPEG: decoded


def test_frame_source_of_a_video_and_of_missing_input(tmp_path):
    path = tmp_path / "v.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 12, (32, 24))
    for v in (40, 120):
        writer.write(np.full((24, 32, 3), v, np.uint8))
    writer.release()
    source = open_source(path)
    assert source.fps == pytest.approx(12.0) and source.files == () and source.sequence is None
    assert [im.shape for im in source.images()] == [(24, 32, 3)] * 2
    assert all(im.flags.c_contiguous for _, im in source.frames())
    with pytest.raises(DataNotFoundError, match="not found"):
        open_source(tmp_path / "absent.mp4")


def test_detections_reader_and_world_results_writer(tmp_path):
    det = tmp_path / "det.txt"
    det.write_text("2,-1,10,20,30,60,5.5,-1,-1,-1\n2,-1,1,2,3,4,1,-1,-1,-1\n4,-1,5,6,7,8,2,-1,-1,-1\n")
    dets = read_detections(det)
    assert sorted(dets) == [2, 4] and dets[2].shape == (2, 5) and dets[4][0].tolist() == [5, 6, 7, 8, 2]
    det.write_text("0,-1,10,20,30,60,5.5,-1,-1,-1\n")
    with pytest.raises(InputError, match="positive integers"):
        read_detections(det)
    res = write_mot_results(tmp_path / "res.txt", np.array([[3, 7, 1, 2, 3, 4, 1.0]]), np.array([[1.25, -2.5]]))
    assert res.read_text() == "3,7,1.000,2.000,3.000,4.000,1.0000,1.2500,-2.5000,0\n"
    assert read_mot(res)[0].tolist() == [3, 7, 1, 2, 3, 4, 1, 1.25, -2.5, 0]
    with pytest.raises(InputError, match="world positions"):
        write_mot_results(tmp_path / "x.txt", np.zeros((2, 7)), np.zeros((1, 2)))
