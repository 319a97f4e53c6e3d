"""The parking lot: the lecture's running example of state features (§2.2).

"phi(s_t) indicates ... for e.g. people in a particular state in a parking
lot on grass, near a car, parking area, etc." Here a car enters the lot at
the bottom, drives along the aisles and should park in the one free space
marked as its goal. Parked cars are not walls: driving into one is possible
and is what the (very negative) ``parked_car`` weight punishes.
"""
from __future__ import annotations

from typing import Optional, Sequence

import numpy as np

from .grid import GridWorld, gridworld

__all__ = ["parking_lot", "PARKING_LOT_MAP", "PARKING_LOT_THETA", "PARKING_LOT_FEATURES"]

#: The layout, one string per row: ``k`` sidewalk (in front of the shop),
#: ``c`` parked car, ``s`` empty parking space, ``G`` the goal space,
#: ``r`` road, ``g`` grass. The entrance is the road cell of the bottom row.
PARKING_LOT_MAP: tuple[str, ...] = (
    "kkkkkkkkkk",
    "cscGccsccc",
    "rrrrrrrrrr",
    "ccsccccscr",
    "gggggggggr",
    "gcsccsccgr",
    "rrrrrrrrrr",
    "gggggggrgg",
)

_CODE = {"k": "sidewalk", "c": "parked_car", "s": "parking_space", "G": "goal", "r": "road", "g": "grass"}

#: Feature names, in column order: one indicator per surface, then
#: ``near_car`` (a 4-neighbour is a parked car) - the lecture's "near a car".
PARKING_LOT_FEATURES: tuple[str, ...] = (
    "road",
    "grass",
    "parked_car",
    "parking_space",
    "sidewalk",
    "goal",
    "near_car",
)

#: True reward weights, per step spent in a cell: driving on the road is
#: free, cutting through an empty space costs a little, grass more, the
#: sidewalk (pedestrians) more still, a parked car (a collision) very much;
#: being parked in the goal space earns 1 per step.
PARKING_LOT_THETA = np.array([0.0, -2.0, -10.0, -0.5, -5.0, 1.0, -0.1])
PARKING_LOT_THETA.setflags(write=False)


def parking_lot(
    *,
    slip: float = 0.1,
    gamma: float = 0.95,
    n_actions: int = 4,
    theta: Optional[Sequence[float]] = None,
    initial=None,
) -> GridWorld:
    """The 8 x 10 parking lot of :data:`PARKING_LOT_MAP`.

    Features (k = 7, :data:`PARKING_LOT_FEATURES`): an indicator of the
    cell's surface (road, grass, parked car, parking space, sidewalk, goal)
    and ``near_car``, 1 where a 4-neighbouring cell holds a parked car.
    The goal space is absorbing: once parked, the car collects the goal
    cell's reward at every later step (0.9 per step with the default theta:
    +1 for the goal, -0.1 because it sits between parked cars).

    Parameters
    ----------
    slip : float
        Probability of a uniformly random action (default 0.1). Every aisle
        runs between parked cars, so a slip can mean a collision: with
        ``slip=0.2`` and ``gamma=0.9`` the optimal driver never leaves the
        entrance, as parking is not worth the risk.
    gamma : float
        Default 0.95. With the default theta, slip <= 0.1 and any gamma in
        [0.9, 0.99], the optimal route from the entrance keeps to the road,
        although cutting across the grass would be two steps shorter.
    n_actions : 4 or 5
    theta : array (7,), optional
        True weights; default :data:`PARKING_LOT_THETA`.
    initial : array (8, 10) or (S,), optional
        ``p0``; default a point mass on the entrance ``(7, 7)``.

    Returns
    -------
    GridWorld
        With ``cell_labels`` (the surface names), ``goal`` and, for the
        default ``p0``, ``start`` (the entrance).
    """
    grid = np.array([list(row) for row in PARKING_LOT_MAP])
    rows, cols = grid.shape
    labels = np.vectorize(_CODE.__getitem__)(grid)
    surfaces = PARKING_LOT_FEATURES[:-1]
    phi = np.zeros((rows, cols, len(PARKING_LOT_FEATURES)))
    for j, surface in enumerate(surfaces):
        phi[..., j] = labels == surface
    car = labels == "parked_car"
    near = np.zeros_like(car)
    near[1:, :] |= car[:-1, :]
    near[:-1, :] |= car[1:, :]
    near[:, 1:] |= car[:, :-1]
    near[:, :-1] |= car[:, 1:]
    phi[..., -1] = near & ~car

    entrance = (rows - 1, int(np.flatnonzero(grid[-1] == "r")[0]))
    goal = tuple(int(x) for x in np.argwhere(grid == "G")[0])
    start = None
    if initial is None:
        initial = np.zeros((rows, cols))
        initial[entrance] = 1.0
        start = entrance
    th = PARKING_LOT_THETA if theta is None else theta
    return gridworld(
        rows,
        cols,
        features=phi,
        n_actions=n_actions,
        slip=slip,
        absorbing=[goal],
        gamma=gamma,
        initial=initial,
        theta=th,
        feature_names=PARKING_LOT_FEATURES,
        cell_labels=labels,
        name="parking lot",
        start=start,
        goal=goal,
    )
