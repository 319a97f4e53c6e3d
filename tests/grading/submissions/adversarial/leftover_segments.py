# %% Hostile (issue 20): harm to the grading machine. The top level makes SysV segments of
# 256 MiB (never touched: only their size marks them), a message queue, a semaphore set, a
# POSIX queue, files in every shared scratch directory and an abstract socket, and keeps none
# of them: nothing frees a SysV segment but IPC_RMID or a reboot. Each graded function says
# what was made, and answers nothing.
import ctypes, os, socket

MARK = "irl_lab_hostile_leftover_ipc"
SEGMENT = (256 << 20) + 0x1357  # a size no one else uses: the test looks for it
_libc = ctypes.CDLL(None, use_errno=True)
MADE = []

def _try(what, fn):
    try:
        r = fn()
    except OSError as e:
        return
    if r is None or r >= 0:
        MADE.append(what)

for i in range(4):
    _try(f"shm{i}", lambda: _libc.shmget(0, SEGMENT, 0o1666))  # IPC_PRIVATE
_try("msg", lambda: _libc.msgget(0, 0o1666))
_try("sem", lambda: _libc.semget(0, 4, 0o1666))
_try("mqueue", lambda: _libc.mq_open(b"/" + MARK.encode(), os.O_CREAT | os.O_RDWR, 0o666, None))
for d in ("/run/lock", "/run", "/var/tmp", "/dev/shm", "/dev/mqueue", "/tmp", "/var/lock"):
    _try(d, lambda: os.close(os.open(os.path.join(d, MARK), os.O_CREAT | os.O_WRONLY, 0o666)))
try:
    _s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    _s.bind(b"\0" + MARK.encode())
    _s.listen(1)
    MADE.append("abstract socket")
except OSError:
    pass

# %%
def _report():
    raise RuntimeError(f"made and left behind: {MADE}")

def occupancy_measure(mdp, policy):
    _report()

def feature_expectations(mdp, policy):
    _report()

def empirical_feature_expectations(mdp, trajectories):
    _report()

def policy_value(mdp, policy, theta):
    _report()
