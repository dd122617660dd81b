"""Training windows from annotated full scenes (pdnav_core.acf.scenes): VOC boxes, real-size positives and
mislocated boxes on people as hard negatives."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pdnav_core.acf import scenes as S
from pdnav_core.errors import InputError

VOC = """<annotation><size><width>64</width><height>48</height><depth>3</depth></size>
<object><name>person</name><truncated>0</truncated><bndbox><xmin>11</xmin><ymin>5</ymin><xmax>30</xmax>
<ymax>44</ymax></bndbox></object>
<object><name>person</name><truncated>1</truncated><bndbox><xmin>40</xmin><ymin>1</ymin><xmax>63</xmax>
<ymax>20</ymax></bndbox></object>
<object><name>dog</name><truncated>0</truncated><bndbox><xmin>1</xmin><ymin>1</ymin><xmax>5</xmax>
<ymax>5</ymax></bndbox></object></annotation>"""


def test_read_voc_boxes(tmp_path: Path) -> None:
    (tmp_path / "a.xml").write_text(VOC)
    boxes, trunc = S.read_voc_boxes(tmp_path / "a.xml")
    np.testing.assert_array_equal(boxes, [[11, 5, 20, 40], [40, 1, 24, 20]])  # inclusive corners
    assert trunc.tolist() == [False, True]
    (tmp_path / "b.xml").write_text("<annotation><object><name>person</name></object>")
    with pytest.raises(InputError, match="b.xml"):
        S.read_voc_boxes(tmp_path / "b.xml")


def test_only_mislocated_boxes_on_people_become_negatives() -> None:
    people = np.array([[100.0, 100.0, 41.0, 100.0]])
    dets = np.array([[100, 100, 41, 100, 9.0],      # on the person: a true positive, never a negative
                     [100, 150, 41, 100, 8.0],      # half a person below: IoU 1/3, mislocated
                     [400, 400, 41, 100, 7.0]])     # far from every box: maybe an unboxed person, not used
    np.testing.assert_array_equal(S.mislocated_boxes(dets, people), dets[1:2])


def test_scene_positives_are_untruncated_people_and_mirrors(shared: Path, tmp_path: Path) -> None:
    src = shared / "datasets" / "inria" / "train_pos_full"
    for name in ("crop001001.jpg", "crop001001.xml", "crop001147.jpg"):  # crop001147 has no annotation
        (tmp_path / name).write_bytes((src / name).read_bytes())
    scenes = S.annotated_scenes(tmp_path)
    assert [p.name for p, _ in scenes] == ["crop001001.jpg"]
    boxes, trunc = S.read_voc_boxes(tmp_path / "crop001001.xml")
    n = int((~trunc & (boxes[:, 3] >= 50)).sum())
    wins = S.scene_positive_windows(scenes, (96, 64), (50.0, 20.5), 50.0)
    assert wins.shape == (2 * n, 96, 64, 3) and n > 0
    np.testing.assert_array_equal(wins[1], wins[0][:, ::-1])
