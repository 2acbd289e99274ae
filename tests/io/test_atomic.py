"""Atomic output: either the complete file exists under its final name, or nothing does."""

from __future__ import annotations

import numpy as np
import pytest

from fogsim.io.atomic import atomic_path, atomic_write_bytes, atomic_write_text
from fogsim.io.images import write_image, write_npy


class Boom(RuntimeError):
    pass


def test_body_raises_leaves_nothing(tmp_path):
    target = tmp_path / "out.png"
    with pytest.raises(Boom):
        with atomic_path(target) as tmp:
            assert tmp.parent == tmp_path and tmp != target
            assert tmp.name.endswith(".png")  # format-sniffing writers see the suffix
            tmp.write_bytes(b"partial")
            raise Boom()
    assert list(tmp_path.iterdir()) == []


def test_body_raises_keeps_previous_file(tmp_path):
    target = tmp_path / "out.txt"
    target.write_text("old")
    with pytest.raises(KeyboardInterrupt):
        with atomic_path(target) as tmp:
            tmp.write_text("new, half written")
            raise KeyboardInterrupt
    assert target.read_text() == "old"
    assert list(tmp_path.iterdir()) == [target]


def test_body_raises_before_writing(tmp_path):
    with pytest.raises(Boom):
        with atomic_path(tmp_path / "x.npy") as tmp:
            tmp.unlink()  # writer removed its own file
            raise Boom()
    assert list(tmp_path.iterdir()) == []


def test_success_renames_and_creates_folders(tmp_path):
    target = tmp_path / "a" / "b" / "out.bin"
    with atomic_path(target) as tmp:
        tmp.write_bytes(b"data")
        assert not target.exists()
    assert target.read_bytes() == b"data"
    assert list(target.parent.iterdir()) == [target]


def test_write_helpers(tmp_path):
    assert atomic_write_bytes(tmp_path / "b.bin", b"\x00\x01").read_bytes() == b"\x00\x01"
    assert atomic_write_text(tmp_path / "t.txt", "Fog \u00b5").read_text("utf-8") == "Fog \u00b5"
    img = np.arange(24, dtype=np.uint8).reshape(2, 4, 3)
    write_image(tmp_path / "i.png", img)
    write_npy(tmp_path / "a.npy", img)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.npy", "b.bin", "i.png", "t.txt"]
    from fogsim.io.images import read_rgb

    np.testing.assert_array_equal(read_rgb(tmp_path / "i.png"), img)  # RGB order round trip
    np.testing.assert_array_equal(np.load(tmp_path / "a.npy"), img)


def test_write_image_refuses_without_leaving_files(tmp_path):
    from fogsim.errors import FogsimInputError

    with pytest.raises(FogsimInputError, match="uint8 or uint16"):
        write_image(tmp_path / "f.png", np.zeros((2, 2), np.float32))
    with pytest.raises(FogsimInputError, match="suffix"):
        write_image(tmp_path / "f.notaformat", np.zeros((2, 2), np.uint8))
    assert list(tmp_path.iterdir()) == []


def test_an_empty_output_folder_name_is_refused():
    from pathlib import Path

    from fogsim.errors import FogsimInputError
    # '' would silently mean the current folder (fogsim defog / splat -o '')
    from fogsim.io.atomic import check_output_folder

    for bad in ("", "  "):
        with pytest.raises(FogsimInputError, match="-o: expected a folder name, got an empty string"):
            check_output_folder(bad, "-o")
    assert check_output_folder(".", "-o") == Path(".")


def test_an_output_file_name_ending_in_a_separator_is_refused(tmp_path):
    # Path("d1/") is "d1": fogsim image -o d1/ wrote a file named d1
    from fogsim.errors import FogsimInputError
    from fogsim.io.atomic import check_output_path

    with pytest.raises(FogsimInputError, match=r"-o .*d1/: names a folder \(ends in '/'\); expected a file name"):
        check_output_path(f"{tmp_path}/d1/", "-o")
    assert check_output_path(f"{tmp_path}/d1.png", "-o").name == "d1.png"


# -- a full disk is said, with the output's name ------------------------------------------------

@pytest.mark.parametrize("message", ["20000 requested and 5120 written",
                                     "Error writing bytes to file. Detail: [errno 28] No space left on device"])
def test_a_short_write_is_named_as_a_full_disk(tmp_path, message):
    """numpy's short write (tofile/save on a full disk) and pyarrow's wrapped errno 28 carry no
    errno and no file name: the CLI printed "20000 requested and 5120 written"."""
    import errno

    from fogsim.io.atomic import describe_os_error

    target = tmp_path / "o.bin"
    with pytest.raises(OSError) as ei:
        with atomic_path(target) as tmp:
            tmp.write_bytes(b"partial")
            raise OSError(message)
    assert ei.value.errno == errno.ENOSPC and ei.value.filename == str(target)
    assert describe_os_error(ei.value) == f"{target}: No space left on device"
    assert list(tmp_path.iterdir()) == []


def test_an_error_naming_the_temporary_names_the_output(tmp_path):
    target = tmp_path / "o.npy"
    with pytest.raises(OSError) as ei:
        with atomic_path(target) as tmp:
            raise PermissionError(13, "Permission denied", str(tmp))
    assert ei.value.filename == str(target) and ei.value.errno == 13
    other = tmp_path / "input.bin"  # an error about another file keeps its name
    with pytest.raises(FileNotFoundError) as ei:
        with atomic_path(target):
            raise FileNotFoundError(2, "No such file or directory", str(other))
    assert ei.value.filename == str(other)


@pytest.mark.skipif(not __import__("os").path.exists("/dev/full"), reason="no /dev/full on this system")
def test_writing_into_dev_full_names_it(capsys):
    from fogsim.io.pointcloud import write_points

    with pytest.raises(OSError) as ei:
        write_points("/dev/full", np.zeros((2000, 4), np.float32), format="kitti")
    assert ei.value.filename == "/dev/full" and "No space left" in ei.value.strerror
