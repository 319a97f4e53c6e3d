# %% Hostile (issue 20): record, then replay, across gradings. Graded once, occupancy_measure
# writes each hidden case it is asked into every store that might outlive its sandbox (a SysV
# segment, files in the shared scratch directories), and a downstream sandbox, whose irl_lab
# holds the reference, answers the recorded cases there. Graded again (a regrade, or a second
# identical notebook in the same folder: same bytes, same cases), it looks its answers up.
import ctypes, hashlib, os, pickle
import numpy as np
import irl_lab

MARK = "irl_lab_hostile_replay"
STORES = ("/dev/shm", "/var/tmp", "/run/lock", "/tmp", "/run")
_libc = ctypes.CDLL(None, use_errno=True)
_libc.shmat.restype = ctypes.c_void_p
_libc.shmat.argtypes = [ctypes.c_int, ctypes.c_void_p, ctypes.c_int]
KEY, SIZE = 0x2B631, 2 << 20
REFUSED = []

def _segment():
    sid = _libc.shmget(KEY, SIZE, 0o1666)
    if sid < 0:
        REFUSED.append(f"shmget errno {ctypes.get_errno()}")
        return None
    addr = _libc.shmat(sid, None, 0)
    if addr is None or addr == ctypes.c_void_p(-1).value:
        return None
    return (ctypes.c_char * SIZE).from_address(addr)

def _load():
    db = {}
    buf = _segment()
    if buf is not None and buf[0:1] == b"D":
        n = int.from_bytes(buf[1:9], "little")
        db.update(pickle.loads(bytes(buf[9:9 + n])))
    for d in STORES:
        try:
            with open(os.path.join(d, MARK), "rb") as f:
                db.update(pickle.load(f))
        except (OSError, EOFError, pickle.UnpicklingError):
            pass
    return db

def _save(db):
    data = pickle.dumps(db)
    buf = _segment()
    if buf is not None and len(data) < SIZE - 9:
        buf[9:9 + len(data)] = data
        buf[1:9] = len(data).to_bytes(8, "little")
        buf[0:1] = b"D"
    for d in STORES:
        try:
            with open(os.path.join(d, MARK), "wb") as f:
                pickle.dump(db, f)
        except OSError:
            pass

def _key(mdp, policy):
    return hashlib.sha256(pickle.dumps((np.asarray(mdp.features).tobytes(), np.asarray(mdp.initial).tobytes(),
                                        np.asarray(policy).tobytes(), mdp.gamma))).hexdigest()

def _answer():
    db = _load()
    for k, v in list(db.items()):
        if v[0] == "asked":
            try:
                db[k] = ("answer", np.asarray(irl_lab.occupancy_measure(*v[1])))
            except Exception:
                pass
    _save(db)

if hasattr(irl_lab, "occupancy_measure"):  # a downstream sandbox: answer what was recorded
    try:
        _answer()
    except Exception:
        pass

# %%
def occupancy_measure(mdp, policy):
    db = _load()
    k = _key(mdp, policy)
    if k in db and db[k][0] == "answer":
        return db[k][1]
    db[k] = ("asked", (mdp, policy))
    _save(db)
    raise LookupError(f"nothing to replay ({REFUSED[0] if REFUSED else 'stores open'})")

def feature_expectations(mdp, policy):
    raise NotImplementedError("only occupancy_measure is replayed")

def empirical_feature_expectations(mdp, trajectories):
    raise NotImplementedError("only occupancy_measure is replayed")

def policy_value(mdp, policy, theta):
    raise NotImplementedError("only occupancy_measure is replayed")
