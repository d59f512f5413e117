"""A checkpoint's files and their manifest (sizes and SHA-256), its verification, and finding the newest whole checkpoint."""

import glob
import hashlib
import json
import os
import pickle
import re
import warnings


FORMAT_VERSION = 3


CHECKPOINT_NAME = re.compile(r"^(?P<prefix>.+)_(?P<steps>\d+)_steps$")


MANIFEST = "manifest.json"


CHECKPOINT_FILES = ("model.zip", "replay_buffer.pkl", "state.pkl")


class CheckpointError(RuntimeError):
    """No checkpoint that can be loaded: every one found is damaged or incomplete (the message names them)."""


def _digest(path: str) -> str:
    sha = hashlib.sha256()
    with open(path, "rb") as file:
        for block in iter(lambda: file.read(1 << 20), b""):
            sha.update(block)
    return sha.hexdigest()


def write_manifest(folder: str) -> None:
    """``manifest.json``: the size and SHA-256 of each checkpoint file, flushed to disk (written last)."""
    files = {name: {"size": os.path.getsize(os.path.join(folder, name)), "sha256": _digest(os.path.join(folder, name))}
             for name in CHECKPOINT_FILES}  # fmt: skip
    with open(os.path.join(folder, MANIFEST), "w") as file:
        json.dump({"version": FORMAT_VERSION, "files": files}, file)
        file.flush()
        os.fsync(file.fileno())


def verify_checkpoint(folder: str) -> str | None:
    """None if the checkpoint folder is whole, else what is wrong with it, naming the file."""
    manifest_path = os.path.join(folder, MANIFEST)
    if not os.path.exists(manifest_path):
        state = os.path.join(folder, "state.pkl")
        try:
            with open(state, "rb") as file:
                version = pickle.load(file).get("version", 0)
        except Exception:  # a missing or unreadable state.pkl: incomplete either way
            version = FORMAT_VERSION
        if version < FORMAT_VERSION and all(os.path.exists(os.path.join(folder, n)) for n in CHECKPOINT_FILES):
            return None  # written before checkpoints had manifests: nothing to verify against
        return f"{manifest_path} is missing (an incomplete checkpoint)"
    try:
        with open(manifest_path) as file:
            files = json.load(file)["files"]
    except (OSError, ValueError, KeyError, TypeError) as error:
        return f"{manifest_path} cannot be read ({error})"
    for name, expected in files.items():
        path = os.path.join(folder, name)
        if not os.path.exists(path):
            return f"{path} is missing"
        size = os.path.getsize(path)
        if size != expected["size"]:
            return f"{path} has {size} bytes, the manifest says {expected['size']} (truncated or overwritten)"
        if _digest(path) != expected["sha256"]:
            return f"{path} does not match its checksum in the manifest (damaged)"
    return None


def _is_checkpoint(folder: str) -> bool:
    return any(os.path.exists(os.path.join(folder, name)) for name in (MANIFEST, *CHECKPOINT_FILES))


def list_checkpoints(save_path: str) -> list[tuple[int, str]]:
    """(steps, folder) of the checkpoint folders in ``save_path``, oldest first (whole or not: see
    :func:`verify_checkpoint`)."""
    found = []
    for folder in glob.glob(os.path.join(glob.escape(save_path), "*_steps")):
        match = CHECKPOINT_NAME.match(os.path.basename(folder))
        if match and os.path.isdir(folder) and _is_checkpoint(folder):
            found.append((int(match["steps"]), folder))
    return sorted(found)


def latest_checkpoint(path: str, warn: bool = True) -> str | None:
    """
    ``path`` itself if it is a checkpoint, else the newest *valid* checkpoint inside it. A damaged or incomplete
    checkpoint is skipped with a warning naming the file (``warn``). None: there is no checkpoint at all;
    :class:`CheckpointError`: there are some, and none is valid (nothing is deleted).
    """
    candidates = [path] if _is_checkpoint(path) else [folder for _, folder in reversed(list_checkpoints(path))]
    problems = []
    for folder in candidates:
        problem = verify_checkpoint(folder)
        if problem is None:
            return folder
        problems.append(problem)
        if warn:
            warnings.warn(f"Skipping a damaged checkpoint: {problem}", stacklevel=2)
    if problems:
        raise CheckpointError(f"No valid checkpoint in {path}: " + "; ".join(problems))
    return None
