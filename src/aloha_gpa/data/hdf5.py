"""Opening HDF5 episode files with errors that name the file and the field (both families' episodes)."""

from __future__ import annotations

from pathlib import Path

import h5py


class EpisodeFormatError(ValueError):
    """An episode file is missing, unreadable or does not follow :mod:`aloha_gpa.data.chunk.schema`."""


def format_error(path: Path, key: str, expected: str, found: str) -> EpisodeFormatError:
    return EpisodeFormatError(f"{path}: {key}: expected {expected}, found {found}")


def open_hdf5(path: Path) -> h5py.File:
    if not path.exists():
        raise EpisodeFormatError(f"{path}: file not found")
    if not h5py.is_hdf5(path):
        raise EpisodeFormatError(f"{path}: not an HDF5 file (no HDF5 signature)")
    try:
        return h5py.File(path, "r")
    except OSError as error:
        raise EpisodeFormatError(f"{path}: unreadable HDF5 file (truncated or corrupt: {error})") from None


def require_dataset(file: h5py.File, path: Path, key: str) -> h5py.Dataset:
    if key not in file:
        raise format_error(path, key, "a dataset", "nothing (missing key)")
    item = file[key]
    if not isinstance(item, h5py.Dataset):
        raise format_error(path, key, "a dataset", "a group")
    return item
