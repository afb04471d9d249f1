"""Where backbone weights come from, and a record of it.

``weights`` arguments throughout the project mean:

* ``None`` -- random initialisation, logged loudly and recorded as ``pretrained: false``;
* ``"pretrained"`` -- the official checkpoint, looked up in the weights directory
  (``$GAP_RL_WEIGHTS_DIR``, default ``~/.cache/gap_rl/weights``) and downloaded from the
  official URL when it is not there; offline, an error says which file to put where;
* a path -- that checkpoint file (``.safetensors`` or a ``torch.save`` file).

Checkpoints are read with ``torch.load(..., weights_only=True)`` or safetensors.
"""

from __future__ import annotations

import hashlib
import logging
import os
import tempfile
import warnings
import zipfile
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path

import torch

log = logging.getLogger(__name__)

StateDict = dict[str, torch.Tensor]


class WeightsUnavailableError(FileNotFoundError):
    """The requested checkpoint is neither on disk nor downloadable."""


@dataclass(frozen=True)
class OfficialCheckpoint:
    """An official checkpoint: its file name, download URL and key layout."""

    filename: str
    url: str
    # maps the loaded file's object to the backbone's own state dict
    extract: Callable[[object], StateDict]


def weights_dir() -> Path:
    return Path(os.environ.get("GAP_RL_WEIGHTS_DIR", Path.home() / ".cache" / "gap_rl" / "weights"))


def read_checkpoint(path: Path) -> object:
    """Load a checkpoint file safely (no pickled code)."""
    if not path.is_file():
        raise WeightsUnavailableError(f"checkpoint file {path} does not exist")
    if path.suffix == ".safetensors":
        from safetensors.torch import load_file

        return load_file(str(path))
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # truncated file, pickle with code, not a checkpoint
        legacy = "" if zipfile.is_zipfile(path) else (
            " (the file is in torch's pre-1.6 format, which torch >= 2.16 no longer reads with weights_only=True: "
            "install torch<2.16 as pyproject.toml pins, or re-save the state dict as .safetensors)")
        raise ValueError(f"could not read checkpoint {path} with weights_only=True{legacy}: {err}") from err


def _download(url: str, dest: Path) -> None:
    dest.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=dest.parent, prefix=dest.name + ".", suffix=".part")
    os.close(fd)
    try:
        torch.hub.download_url_to_file(url, tmp, progress=True)
        os.replace(tmp, dest)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def sha256(path: Path, chunk: int = 1 << 20) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(chunk):
            digest.update(block)
    return digest.hexdigest()


def checkpoint_file(backbone: str, weights: str | os.PathLike, official: OfficialCheckpoint | None) -> Path:
    """The checkpoint file a ``weights`` argument (``"pretrained"`` or a path) names, on disk:
    an official checkpoint missing from :func:`weights_dir` is downloaded first; a file that is
    neither there nor downloadable raises :class:`WeightsUnavailableError` saying what to fetch."""
    if str(weights) != "pretrained":
        path = Path(weights).expanduser()
        if not path.is_file():
            raise WeightsUnavailableError(f"weights file {path} for backbone {backbone!r} does not exist")
        return path
    if official is None:
        raise ValueError(f"backbone {backbone!r} has no official checkpoint; pass a file path")
    path = weights_dir() / official.filename
    if not path.is_file():
        try:
            log.info("downloading %s weights from %s to %s", backbone, official.url, path)
            _download(official.url, path)
        except Exception as err:
            raise WeightsUnavailableError(
                f"pretrained weights for {backbone!r} are not available offline: {path} does "
                f"not exist and downloading {official.url} failed ({type(err).__name__}: {err}). "
                f"Fetch that file on a machine with internet access and put it at {path} (or set "
                f"GAP_RL_WEIGHTS_DIR), or pass its path as weights=..."
            ) from err
    return path


def resolve_weights(
    backbone: str,
    weights: str | os.PathLike | None,
    official: OfficialCheckpoint | None,
) -> tuple[StateDict | None, dict]:
    """Turn a ``weights`` argument into a state dict (or None) and its provenance record."""
    if weights is None:
        message = (
            f"backbone {backbone!r} is RANDOMLY INITIALISED (weights=None): results will not "
            "reflect the pretrained model"
        )
        log.warning(message)
        warnings.warn(message, stacklevel=3)
        return None, {"backbone": backbone, "pretrained": False, "source": "random-init"}

    path = checkpoint_file(backbone, weights, official)
    url = official.url if str(weights) == "pretrained" else None
    raw = read_checkpoint(path)
    extract = official.extract if official is not None else _as_state_dict
    try:
        state = extract(raw)
    except KeyError as err:
        raise ValueError(
            f"checkpoint {path} is not in the layout expected for {backbone!r}: missing key {err}"
        ) from err
    provenance = {
        "backbone": backbone,
        "pretrained": True,
        "source": str(path),
        "url": url,
        "sha256": sha256(path),
    }
    return state, provenance


def _as_state_dict(raw: object) -> StateDict:
    if not isinstance(raw, Mapping) or not all(isinstance(v, torch.Tensor) for v in raw.values()):
        raise ValueError("expected a flat mapping of parameter names to tensors")
    return dict(raw)


def load_into(module: torch.nn.Module, state: StateDict, *, backbone: str, source: str) -> None:
    """Strict load with an error that lists what did not match."""
    result = module.load_state_dict(state, strict=False)
    if result.missing_keys or result.unexpected_keys:
        raise ValueError(
            f"weights {source} do not fit backbone {backbone!r}: missing {result.missing_keys[:8]}"
            f"{' ...' if len(result.missing_keys) > 8 else ''}, unexpected {result.unexpected_keys[:8]}"
            f"{' ...' if len(result.unexpected_keys) > 8 else ''}"
        )
