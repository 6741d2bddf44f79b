"""What the SE(2) search's compiled code asks of Python while it runs, through object-mode
calls (about a microsecond each): Coal's exact distance of a pose, the fine check of a motion
that leaves a start closer than a motion's margin, the arm motion of a switch between arm
modes, and the clock. One `Callbacks` is current at a time (`using`)."""

from __future__ import annotations

from numba import njit, objmode


class Callbacks:
    """What the compiled search asks of Python (see the module's docstring): `exact(member,
    x, y, theta) -> metres`, `departure(parent_pose, samples, pose, mode) -> 0 refused, 1 clear,
    2 clear and still departing`, `switch(node, pose, mode, parents) -> (ok, extra)`,
    `out_of_time() -> bool`. One is current while a search runs (`using`)."""

    def exact(self, member, x, y, theta):
        raise NotImplementedError

    def departure(self, parent_pose, samples, pose, mode):
        raise NotImplementedError

    def switch(self, node, pose, mode, parents):
        raise NotImplementedError

    def out_of_time(self):
        return False


_CURRENT: list[Callbacks] = []


class using:
    """`with using(callbacks):` makes them the current ones for the searches inside."""

    def __init__(self, callbacks: Callbacks):
        self.callbacks = callbacks

    def __enter__(self):
        _CURRENT.append(self.callbacks)

    def __exit__(self, *exc):
        _CURRENT.pop()


def _exact(member, x, y, theta):
    return float(_CURRENT[-1].exact(int(member), float(x), float(y), float(theta)))


def _departure(parent_pose, samples, pose, mode):
    return int(_CURRENT[-1].departure(parent_pose.copy(), samples.copy(), pose.copy(), int(mode)))


def _switch(node, pose, mode, parents):
    ok, extra = _CURRENT[-1].switch(int(node), pose.copy(), int(mode), parents)
    return int(bool(ok)), float(extra)


def _out_of_time():
    return int(bool(_CURRENT[-1].out_of_time()))


# Each object-mode call sits in a function of its own: numba lowers them wrongly inside the
# search's loop.
@njit(cache=True)
def _ask_exact(member, x, y, theta):
    with objmode(d="float64"):
        d = _exact(member, x, y, theta)
    return d


@njit(cache=True)
def _ask_departure(parent_pose, samples, pose, mode):
    with objmode(answer="int64"):
        answer = _departure(parent_pose, samples, pose, mode)
    return answer


@njit(cache=True)
def _ask_switch(node, pose, mode, parents):
    with objmode(ok="int64", extra="float64"):
        ok, extra = _switch(node, pose, mode, parents)
    return ok, extra


@njit(cache=True)
def _ask_out_of_time():
    with objmode(late="int64"):
        late = _out_of_time()
    return late
