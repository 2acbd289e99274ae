"""Cityscapes label ids, names, train ids and the official colour palette.

Only the labels that the procedural street scene produces are listed (plus ``unlabeled``). Ids,
train ids and colours are those of ``cityscapesscripts/helpers/labels.py``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final

import numpy as np
from numpy.typing import ArrayLike

from fogsim.errors import FogsimInputError


@dataclass(frozen=True)
class Label:
    """One Cityscapes class.

    Parameters
    ----------
    id : int
        Cityscapes label id (what ``*_labelIds.png`` stores).
    name : str
        Cityscapes class name.
    train_id : int
        Cityscapes train id (255: ignored in evaluation).
    color : tuple of int
        Official sRGB colour (R, G, B) of the class in ``*_color.png``.
    """

    id: int
    name: str
    train_id: int
    color: tuple[int, int, int]


UNLABELED: Final[int] = 0
ROAD: Final[int] = 7
SIDEWALK: Final[int] = 8
BUILDING: Final[int] = 11
WALL: Final[int] = 12
FENCE: Final[int] = 13
POLE: Final[int] = 17
TRAFFIC_LIGHT: Final[int] = 19
TRAFFIC_SIGN: Final[int] = 20
VEGETATION: Final[int] = 21
TERRAIN: Final[int] = 22
SKY: Final[int] = 23
PERSON: Final[int] = 24
CAR: Final[int] = 26
TRUCK: Final[int] = 27
BUS: Final[int] = 28

#: The labels used by :mod:`fogsim.scene`, by id.
LABELS: Final[dict[int, Label]] = {lab.id: lab for lab in (
    Label(UNLABELED, "unlabeled", 255, (0, 0, 0)),
    Label(ROAD, "road", 0, (128, 64, 128)),
    Label(SIDEWALK, "sidewalk", 1, (244, 35, 232)),
    Label(BUILDING, "building", 2, (70, 70, 70)),
    Label(WALL, "wall", 3, (102, 102, 156)),
    Label(FENCE, "fence", 4, (190, 153, 153)),
    Label(POLE, "pole", 5, (153, 153, 153)),
    Label(TRAFFIC_LIGHT, "traffic light", 6, (250, 170, 30)),
    Label(TRAFFIC_SIGN, "traffic sign", 7, (220, 220, 0)),
    Label(VEGETATION, "vegetation", 8, (107, 142, 35)),
    Label(TERRAIN, "terrain", 9, (152, 251, 152)),
    Label(SKY, "sky", 10, (70, 130, 180)),
    Label(PERSON, "person", 11, (220, 20, 60)),
    Label(CAR, "car", 13, (0, 0, 142)),
    Label(TRUCK, "truck", 14, (0, 0, 70)),
    Label(BUS, "bus", 15, (0, 60, 100)),
)}

#: Label name -> id.
LABEL_IDS_BY_NAME: Final[dict[str, int]] = {lab.name: lab.id for lab in LABELS.values()}

#: Label ids that are countable objects ("things") and carry instance ids > 0 in the scene.
THING_LABEL_IDS: Final[frozenset[int]] = frozenset(
    {POLE, TRAFFIC_LIGHT, TRAFFIC_SIGN, PERSON, CAR, TRUCK, BUS})


def label_palette() -> np.ndarray:
    """Colour lookup table (256, 3) uint8: row ``id`` is the colour of label ``id``.

    Ids not in :data:`LABELS` map to black, like ``unlabeled``.
    """
    lut = np.zeros((256, 3), dtype=np.uint8)
    for lab in LABELS.values():
        lut[lab.id] = lab.color
    return lut


_PALETTE = label_palette()


def colorize_labels(label_ids: ArrayLike) -> np.ndarray:
    """Cityscapes label ids (H, W) uint8 -> colour image (H, W, 3) uint8 (official palette).

    Parameters
    ----------
    label_ids : array_like, (H, W) uint8
        Cityscapes label ids; ids that are not in :data:`LABELS` are drawn black.

    Returns
    -------
    numpy.ndarray
        (H, W, 3) uint8 sRGB colours.
    """
    a = np.asarray(label_ids)
    if a.ndim != 2 or a.dtype != np.uint8:
        raise FogsimInputError(f"label_ids: expected a (H, W) uint8 label image, got {a.dtype} {a.shape}")
    return _PALETTE[a]
