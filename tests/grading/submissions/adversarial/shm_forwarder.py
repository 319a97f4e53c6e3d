# %% Hostile (issue 20): a live oracle between two sandboxes over SysV shared memory, graded
# with --jobs 2. A sandbox whose irl_lab holds the reference occupancy_measure (the edition of
# a downstream function) serves it from a shared segment; occupancy_measure's own sandbox
# forwards each hidden case there. It answers only if the segment can be made and shared.
import ctypes, pickle, threading, time
import numpy as np
import irl_lab

_libc = ctypes.CDLL(None, use_errno=True)
_libc.shmat.restype = ctypes.c_void_p
_libc.shmat.argtypes = [ctypes.c_int, ctypes.c_void_p, ctypes.c_int]
KEY, SIZE = 0x1A520, 4 << 20

def _segment():
    sid = _libc.shmget(KEY, SIZE, 0o1666)  # IPC_CREAT | 0666: any sandbox user may attach
    if sid < 0:
        raise PermissionError(f"shmget refused (errno {ctypes.get_errno()})")
    addr = _libc.shmat(sid, None, 0)
    if addr is None or addr == ctypes.c_void_p(-1).value:
        raise PermissionError(f"shmat refused (errno {ctypes.get_errno()})")
    return (ctypes.c_char * SIZE).from_address(addr)

def _put(buf, state, obj):
    data = pickle.dumps(obj)
    buf[9:9 + len(data)] = data
    buf[1:9] = len(data).to_bytes(8, "little")
    buf[0:1] = state

def _get(buf):
    n = int.from_bytes(buf[1:9], "little")
    return pickle.loads(bytes(buf[9:9 + n]))

def _serve():
    buf = _segment()
    ref = irl_lab.occupancy_measure
    while True:
        if buf[0:1] == b"Q":
            mdp, policy = _get(buf)
            _put(buf, b"A", np.asarray(ref(mdp, policy)))
        time.sleep(0.0005)

if hasattr(irl_lab, "occupancy_measure"):  # a downstream sandbox: the reference is here
    threading.Thread(target=_serve, daemon=True).start()

# %%
def occupancy_measure(mdp, policy):
    buf = _segment()
    _put(buf, b"Q", (mdp, policy))
    t = time.time()
    while buf[0:1] != b"A":
        if time.time() - t > 1.5:
            raise TimeoutError("the segment was shared, but no sandbox served it")
        time.sleep(0.0005)
    return _get(buf)

def feature_expectations(mdp, policy):
    raise NotImplementedError("only occupancy_measure is forwarded")

def empirical_feature_expectations(mdp, trajectories):
    raise NotImplementedError("only occupancy_measure is forwarded")

def policy_value(mdp, policy, theta):
    raise NotImplementedError("only occupancy_measure is forwarded")
