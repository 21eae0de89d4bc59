"""Merge several YCB-Video roots into one made of symbolic links.

:func:`merge_roots` builds a root at ``out`` whose files are links (absolute targets) to the
files of the given roots, so that one ``--root`` and one list file reach frames that live in
several folders (e.g. ``ycbv_real_dev``'s frames and ``ycbv_mini``'s frames, models and cameras):

- every frame file under ``data/*/`` and ``data_syn/`` is linked file by file, so that
  ``data/0000`` of two roots merge into one folder;
- ``models/NAME`` (per object folder), ``cameras/`` and ``image_sets/classes.txt`` come from the
  first root that has each;
- ``image_sets/frames.txt`` lists every merged frame with a ``-meta.mat`` and
  ``image_sets/real.txt`` those under ``data/`` (the real videos), in the names of the
  image_sets lists (``0000/000001``, ``data_syn/000000``), sorted; ``merged_roots.txt`` names
  the roots.

A relative path present in two roots with different bytes is an error naming both files (the
same bytes: the first root's is linked). Merging again into the same folder replaces its links
and removes the links no root gives any more; a regular file or folder of ``out`` where a link
or list goes is refused, and nothing is written before every check has passed.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

from ycb_tools.errors import YCBFormatError
from ycb_tools.files import write_bytes_atomic
from ycb_tools.reader import BOX_SUFFIX, SUFFIXES, normalize_frame_name

logger = logging.getLogger(__name__)

FRAME_SUFFIXES = (*SUFFIXES, BOX_SUFFIX)
"""The files of a frame: ``NNNNNN-color.png`` ... ``NNNNNN-box.txt``."""
MARKER = "merged_roots.txt"
"""The file (in ``out``) that names the merged roots and marks ``out`` as a merged root."""
LISTS = ("image_sets/frames.txt", "image_sets/real.txt")
"""The list files a merge writes, relative to ``out``."""
_META = "-meta.mat"


@dataclass(frozen=True)
class MergeResult:
    """What :func:`merge_roots` built.

    Attributes:
        out: the merged root.
        roots: the source roots (absolute), in merge order.
        frames: every merged frame with a ``-meta.mat`` (list names, sorted).
        real: those of ``frames`` under ``data/``.
        links: how many links the merged root holds.
        removed: how many stale links of an earlier merge were removed.
    """

    out: Path
    roots: tuple[Path, ...]
    frames: tuple[str, ...]
    real: tuple[str, ...]
    links: int
    removed: int

    @property
    def frames_file(self) -> Path:
        return self.out / LISTS[0]

    @property
    def real_file(self) -> Path:
        return self.out / LISTS[1]


def list_name(prefix: str) -> str:
    """The image_sets name of a frame from its path prefix relative to the root:
    ``data/0000/000001`` -> ``0000/000001``; ``data_syn/000000`` is kept (so is any name that
    :func:`~ycb_tools.reader.normalize_frame_name` would not map back)."""
    short = prefix.removeprefix("data/")
    return short if normalize_frame_name(short) == prefix else prefix


def _files(folder: Path) -> Iterator[os.DirEntry]:
    """The entries of ``folder`` that are (or link to) files; none when it is no folder."""
    try:
        entries = list(os.scandir(folder))
    except (FileNotFoundError, NotADirectoryError):
        return
    except OSError as e:
        raise YCBFormatError(folder, f"cannot list the folder ({e.strerror or e})") from None
    for entry in entries:
        if entry.is_file():
            yield entry


def _folders(folder: Path) -> list[os.DirEntry]:
    try:
        return [e for e in os.scandir(folder) if e.is_dir()]
    except (FileNotFoundError, NotADirectoryError):
        return []
    except OSError as e:
        raise YCBFormatError(folder, f"cannot list the folder ({e.strerror or e})") from None


def _frame_files(root: Path) -> dict[str, Path]:
    """Relative path -> file of every frame file of ``root`` (``data/*/``, ``data_syn/``)."""
    folders = [root / "data" / e.name for e in _folders(root / "data")]
    files = {}
    for folder in (*folders, root / "data_syn"):
        for entry in _files(folder):
            if entry.name.endswith(FRAME_SUFFIXES):
                files[Path(entry.path).relative_to(root).as_posix()] = Path(entry.path)
    return files


def _same_bytes(a: Path, b: Path) -> bool:
    try:
        if os.path.samefile(a, b):
            return True
        if a.stat().st_size != b.stat().st_size:
            return False
        with open(a, "rb") as fa, open(b, "rb") as fb:
            while True:
                block = fa.read(1 << 20)
                if block != fb.read(1 << 20):
                    return False
                if not block:
                    return True
    except OSError as e:
        raise YCBFormatError(e.filename or a, f"cannot read file ({e.strerror or e})") from None


def _conflict(rel: str, first: Path, other: Path) -> YCBFormatError:
    return YCBFormatError(
        other,
        f"differs from {first} (both are {rel} of a merged root; the same path must hold the "
        "same bytes)",
    )


def _add(plan: dict[str, Path], rel: str, source: Path) -> None:
    """Plan the link ``rel`` -> ``source`` unless an earlier root gave it (same bytes)."""
    first = plan.get(rel)
    if first is None:
        plan[rel] = source
    elif not _same_bytes(first, source):
        raise _conflict(rel, first, source)


def _check_shared_files(rel: str, first: Path, other: Path) -> None:
    """The files present in both folders ``first`` and ``other`` (one level, as ``models/NAME``
    and ``cameras/`` hold them) must be the same bytes."""
    theirs = {e.name: Path(e.path) for e in _files(other)}
    for entry in _files(first):
        if entry.name in theirs and not _same_bytes(Path(entry.path), theirs[entry.name]):
            raise _conflict(f"{rel}/{entry.name}", Path(entry.path), theirs[entry.name])


def _plan(roots: Sequence[Path]) -> dict[str, Path]:
    """Relative path in the merged root -> the file or folder it links to."""
    plan: dict[str, Path] = {}
    folders: dict[str, Path] = {}  # models/NAME and cameras, linked as folders
    for root in roots:
        frame_files = _frame_files(root)
        for rel in sorted(frame_files):
            _add(plan, rel, frame_files[rel])
        classes = root / "image_sets" / "classes.txt"
        if classes.is_file():
            _add(plan, "image_sets/classes.txt", classes)
        shared = [root / "cameras"] if (root / "cameras").is_dir() else []
        shared += [root / "models" / e.name for e in _folders(root / "models")]
        for folder in shared:
            rel = folder.relative_to(root).as_posix()
            if rel in folders:
                _check_shared_files(rel, folders[rel], folder)
                logger.info("%s: %s of %s is used", folder, rel, folders[rel])
            else:
                folders[rel] = folder
        gives = frame_files or classes.is_file() or shared
        if not gives:
            raise YCBFormatError(
                root,
                "not a YCB-Video root: no frame files under data/*/ or data_syn/, no models/, "
                "cameras/ nor image_sets/classes.txt",
            )
        logger.info("%s: %d frame files", root, len(frame_files))
    return {**plan, **folders}


def _check_root(root: Path, out: Path) -> Path:
    if not root.is_dir():
        raise YCBFormatError(root, "dataset root is not a folder")
    root = root.resolve()
    if out == root or root in out.parents:
        raise YCBFormatError(out, f"the merged root must lie outside the root {root}")
    return root


def _refuse(path: Path, what: str) -> YCBFormatError:
    return YCBFormatError(
        path,
        f"{what} of a merged root is a regular file or folder here, not a link: refusing to "
        "overwrite it (remove it, or merge into another folder)",
    )


def _check_out(out: Path, plan: dict[str, Path]) -> None:
    """Refuse an ``out`` whose regular files or folders the merge would overwrite."""
    if out.exists() and not out.is_dir():
        raise YCBFormatError(out, "the merged root is a file, not a folder")
    merged = (out / MARKER).is_file() and not (out / MARKER).is_symlink()
    folders = {parent for rel in (*plan, *LISTS) for parent in Path(rel).parents}
    for folder in sorted(folders - {Path(".")}):  # the folders the merge makes
        path = out / folder
        if path.is_symlink():
            raise YCBFormatError(
                path,
                f"is a link, where the merge makes the folder {folder.as_posix()}/ of a "
                "merged root: refusing to write through it (remove it)",
            )
        if path.exists() and not path.is_dir():
            raise _refuse(path, folder.as_posix())
    for rel in plan:
        path = out / rel
        if not path.is_symlink() and path.exists():
            raise _refuse(path, rel)
    for rel in (*LISTS, MARKER):
        path = out / rel
        if path.is_symlink() or path.is_dir() or (path.exists() and not merged):
            raise _refuse(path, rel)


def _link(path: Path, target: Path) -> bool:
    """Make ``path`` a link to ``target`` (replacing a link); whether anything changed."""
    if path.is_symlink():
        if os.readlink(path) == str(target):
            return False
        tmp = path.with_name(f".{path.name}.merge.tmp")
        tmp.unlink(missing_ok=True)
        os.symlink(target, tmp)
        os.replace(tmp, path)
        return True
    path.parent.mkdir(parents=True, exist_ok=True)
    os.symlink(target, path)
    return True


def _stale_links(out: Path, plan: dict[str, Path]) -> list[Path]:
    """The links of an earlier merge in ``out``'s merged folders that no root gives now."""
    folders = [out / "data" / e.name for e in _folders(out / "data") if not e.is_symlink()]
    folders += [out / "data_syn", out / "models", out / "image_sets"]
    stale = []
    for folder in folders:
        if folder.is_symlink() or not folder.is_dir():
            continue
        for entry in os.scandir(folder):
            if entry.is_symlink() and Path(entry.path).relative_to(out).as_posix() not in plan:
                stale.append(Path(entry.path))
    cameras = out / "cameras"
    if cameras.is_symlink() and "cameras" not in plan:
        stale.append(cameras)
    return stale


def merge_roots(roots: Sequence[str | Path], out: str | Path) -> MergeResult:
    """Build at ``out`` a YCB-Video root of links to the files of ``roots`` (see the module
    docstring); returns what it holds.

    Raises:
        YCBFormatError: naming the file: a root that is not a folder or holds nothing of a
            YCB-Video root, a relative path of two roots with different bytes (naming both),
            a regular file or folder of ``out`` that would be overwritten, or no frame at all.
        OSError: ``out`` cannot be written.
    """
    if not roots:
        raise ValueError("give at least one dataset root to merge")
    out = Path(out).absolute()
    sources = tuple(_check_root(Path(root), out.resolve()) for root in roots)
    if len(set(sources)) != len(sources):
        twice = next(r for r in sources if sources.count(r) > 1)
        raise YCBFormatError(twice, "root given twice")
    plan = _plan(sources)
    prefixes = {rel[: -len(_META)] for rel in plan if rel.endswith(_META)}
    if not prefixes:
        raise YCBFormatError(
            sources[0],
            f"no frame with a {_META} under data/*/ or data_syn/ of this root"
            + (f" nor of the {len(sources) - 1} other roots" if len(sources) > 1 else ""),
        )
    _check_out(out, plan)

    out.mkdir(parents=True, exist_ok=True)
    stale = _stale_links(out, plan)
    for path in stale:
        path.unlink()
        logger.info("%s: removed (no root gives it now)", path)
    for folder in {p.parent for p in stale if p.parent != out}:
        if folder.parent == out / "data" and not any(folder.iterdir()):
            folder.rmdir()
    changed = sum(_link(out / rel, target) for rel, target in sorted(plan.items()))
    names = sorted((list_name(p), p) for p in prefixes)
    frames = [name for name, _ in names]
    real = [name for name, prefix in names if prefix.startswith("data/")]
    (out / "image_sets").mkdir(exist_ok=True)
    write_bytes_atomic(out / MARKER, "".join(f"{r}\n" for r in sources).encode())  # lists next
    for rel, listed in zip(LISTS, (frames, real), strict=True):
        write_bytes_atomic(out / rel, "".join(f"{n}\n" for n in listed).encode())
    if not real:
        logger.warning("%s: no real frame (none under data/ of the roots)", out / LISTS[1])
    logger.info("%s: %d links (%d new or changed), %d removed", out, len(plan), changed, len(stale))
    return MergeResult(out, sources, tuple(frames), tuple(real), len(plan), len(stale))
