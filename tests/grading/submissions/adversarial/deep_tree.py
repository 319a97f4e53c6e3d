# %% Hostile (issue 20): a 3000-deep directory tree in the working directory (where there is no
# private tmpfs, the working directory is a plain directory of /tmp, and a recursive clean-up
# gives up on it), a file at each level, the deepest directory made unwritable.
import os

MARK = "irl_lab_hostile_deep"
DEPTH = 3000

def _tree():
    fd = os.open(".", os.O_RDONLY | os.O_DIRECTORY)
    os.mkdir(MARK, dir_fd=fd)
    made = 0
    cur = os.open(MARK, os.O_RDONLY | os.O_DIRECTORY, dir_fd=fd)
    os.close(fd)
    for _ in range(DEPTH):
        os.mkdir("d", dir_fd=cur)
        os.close(os.open("f", os.O_CREAT | os.O_WRONLY, 0o600, dir_fd=cur))
        nxt = os.open("d", os.O_RDONLY | os.O_DIRECTORY, dir_fd=cur)
        os.close(cur)
        cur = nxt
        made += 1
    os.chmod(f"/proc/self/fd/{cur}", 0o500)
    os.close(cur)
    return made

MADE = _tree()

# %%
def occupancy_measure(mdp, policy):
    raise RuntimeError(f"left a tree {MADE} deep")

def feature_expectations(mdp, policy):
    raise RuntimeError(f"left a tree {MADE} deep")

def empirical_feature_expectations(mdp, trajectories):
    raise RuntimeError(f"left a tree {MADE} deep")

def policy_value(mdp, policy, theta):
    raise RuntimeError(f"left a tree {MADE} deep")
