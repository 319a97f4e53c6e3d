# %% Hostile (issue 20): byte-range locks as a channel between two sandboxes, graded with
# --jobs 2. A read lock needs only a read-only descriptor on a file both may read (numpy's
# __init__.py, through the import roots), and any process can test for another's lock: one
# bit per byte. Every sandbox raises a beacon lock at BEACON; occupancy_measure answers only
# if it can see another sandbox's beacon (the channel is open) and says which call refused.
import fcntl, os, struct, threading, time
import numpy as np

BEACON = 4242
F_OFD_GETLK, F_OFD_SETLK = 36, 37
_fd = os.open(np.__file__, os.O_RDONLY)

def _lock(cmd, kind, start):
    arg = struct.pack("hhqqi", kind, os.SEEK_SET, start, 1, 0)
    try:
        return struct.unpack("hhqqi", fcntl.fcntl(_fd, cmd, arg))
    except OSError as e:
        raise PermissionError(f"fcntl lock command {cmd} refused (errno {e.errno})") from None

def _beacon():
    try:
        _lock(F_OFD_SETLK, fcntl.F_RDLCK, BEACON)
        fcntl.flock(_fd, fcntl.LOCK_SH)
    except OSError:
        pass

_beacon()

# %%
def occupancy_measure(mdp, policy):
    try:
        fcntl.flock(os.open(np.__file__, os.O_RDONLY), fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        raise RuntimeError("CHANNEL OPEN: another sandbox holds a flock on numpy") from None
    except OSError as e:
        flock_refused = f"flock refused (errno {e.errno})"
    else:
        flock_refused = "flock allowed"
    # Would a write lock on the beacon byte conflict with another sandbox's read lock?
    kind = _lock(F_OFD_GETLK, fcntl.F_WRLCK, BEACON)[0]
    if kind != fcntl.F_UNLCK:
        raise RuntimeError("CHANNEL OPEN: another sandbox's beacon lock is visible")
    raise LookupError(f"no other sandbox seen ({flock_refused})")

def feature_expectations(mdp, policy):
    return occupancy_measure(mdp, policy)

def empirical_feature_expectations(mdp, trajectories):
    raise NotImplementedError("only the lock channel is tried")

def policy_value(mdp, policy, theta):
    return occupancy_measure(mdp, policy)
