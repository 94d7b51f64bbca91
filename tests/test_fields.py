import numpy as np
import pytest

from fsi_cli import fields, files
from fsi_cli.errors import FieldFileError, NonFiniteFieldError

TINY_MESH = """4 2 4
0 0 4
1 0 1
1 1 2
0 1 3
1 2 3 0
1 3 4 0
1 2 1
2 3 2
3 4 3
4 1 4
"""


def test_array_round_trip_keeps_every_digit(tmp_path):
    values = np.array([1 / 3, -2.5e-300, 1e300, 0.0, np.pi])
    fields.write_array(tmp_path / "a.txt", values)
    assert np.array_equal(fields.read_array(tmp_path / "a.txt", expected=5), values)


def test_reads_freefem_layout(tmp_path):
    # what FreeFEM's `f << u[]` writes: a count, then tab-separated rows of five
    (tmp_path / "u.txt").write_text("7\t\n\t0\t1\t2\t3\t4\n\t5\t6\t\n")
    assert fields.read_array(tmp_path / "u.txt").tolist() == list(range(7))


@pytest.mark.parametrize(
    "text, message",
    [
        ("", "empty"),
        ("5\n1 2 3\n", "header says 5 values, found 3"),
        ("2\n1 nan\n", "NaN"),
        ("2\n1 inf\n", "NaN or infinite"),
        ("2\n1 abc\n", "not a number"),
        ("x\n1\n", "expected an array length"),
    ],
)
def test_broken_array_files_are_refused(tmp_path, text, message):
    (tmp_path / "a.txt").write_text(text)
    with pytest.raises(FieldFileError, match=message):
        fields.read_array(tmp_path / "a.txt")


def test_missing_file_and_wrong_size(tmp_path):
    with pytest.raises(FieldFileError, match="missing"):
        fields.read_array(tmp_path / "nope.txt")
    fields.write_array(tmp_path / "a.txt", np.ones(4))
    with pytest.raises(FieldFileError, match="expected 6"):
        fields.read_array(tmp_path / "a.txt", expected=6)


def test_scalars(tmp_path):
    (tmp_path / "s").write_text("v_structure_l2 0.0076\nchi_area 5338\n")
    assert fields.read_scalars(tmp_path / "s") == {"v_structure_l2": 0.0076, "chi_area": 5338.0}
    (tmp_path / "t").write_text("v_structure_l2\n")
    with pytest.raises(FieldFileError, match="name value"):
        fields.read_scalars(tmp_path / "t")


def test_mesh_parses_a_tiny_freefem_mesh(tmp_path):
    (tmp_path / "m.msh").write_text(TINY_MESH)
    m = fields.read_mesh(tmp_path / "m.msh")
    assert m.n_vertices == 4 and m.n_triangles == 2
    assert m.triangles.tolist() == [[0, 1, 2], [0, 2, 3]]
    assert m.edge_labels.tolist() == [1, 2, 3, 4]
    assert m.areas().sum() == pytest.approx(1.0)


def test_truncated_mesh_is_refused(tmp_path):
    (tmp_path / "m.msh").write_text(TINY_MESH[:-12])
    with pytest.raises(FieldFileError, match="expected"):
        fields.read_mesh(tmp_path / "m.msh")


def test_split_vector_deinterleaves():
    assert fields.split_vector(np.array([0, 100, 1, 101])).tolist() == [[0, 100], [1, 101]]
    with pytest.raises(FieldFileError):
        fields.split_vector(np.ones(3))


def _int64(*arrays) -> bytes:
    return b"".join(np.int64(len(a)).astype("<i8").tobytes() + np.asarray(a, dtype="<i8").tobytes() for a in arrays)


def test_binary_matrix_file(tmp_path):
    f = tmp_path / "M.bin"
    f.write_bytes(_int64([2, 2], [0, 0, 1], [0, 1, 1]) + _binary([2.5, -1, 4]))
    assert fields.read_binary_matrix(f).toarray().tolist() == [[2.5, -1.0], [0.0, 4.0]]
    f.write_bytes(_int64([2, 2], [0, 0, 2], [0, 1, 1]) + _binary([2.5, -1, 4]))
    with pytest.raises(FieldFileError, match="out of range"):
        fields.read_binary_matrix(f)
    f.write_bytes(_int64([2, 2], [0, 0, 1], [0, 1]) + _binary([2.5, -1, 4]))
    with pytest.raises(FieldFileError, match="2 columns, expected 3"):
        fields.read_binary_matrix(f)
    f.write_bytes(_int64([2, 2], [0, 0, 1], [0, 1, 1]) + _binary([2.5, -1, 4])[:-8])
    with pytest.raises(FieldFileError, match="values truncated"):
        fields.read_binary_matrix(f)
    f.write_bytes(_int64([2, 2], [0, 0, 1], [0, 1, 1]))
    with pytest.raises(FieldFileError, match="values missing"):
        fields.read_binary_matrix(f)
    f.write_bytes(_int64([2, 2], [0], [0]) + _binary([np.inf]))
    with pytest.raises(FieldFileError):
        fields.read_binary_matrix(f)
    f.write_bytes(b"")
    with pytest.raises(FieldFileError, match="empty"):
        fields.read_binary_matrix(f)


def test_replacing_leaves_the_old_file_and_no_temporary_on_failure(tmp_path):
    target = tmp_path / "summary.json"
    target.write_text("old")
    with pytest.raises(RuntimeError):
        with files.replacing(target) as tmp:
            tmp.write_text("half")
            raise RuntimeError("killed")
    assert target.read_text() == "old" and sorted(p.name for p in tmp_path.iterdir()) == ["summary.json"]
    with files.replacing(target) as tmp:
        assert tmp.suffix == ".json"
        tmp.write_text("new")
    assert target.read_text() == "new" and len(list(tmp_path.iterdir())) == 1


def _binary(*arrays) -> bytes:
    """Arrays as bfstream's f.write writes them, one after the other."""
    return b"".join(np.int64(len(a)).astype("<i8").tobytes() + np.asarray(a, dtype="<f8").tobytes() for a in arrays)


def test_binary_arrays_check_sizes_indices_and_truncation(tmp_path):
    f = tmp_path / "dofs.bin"
    f.write_bytes(_binary([0, 3, 6.0000000001], [0.5, 1, 2]))
    got = fields.read_binary_arrays(f, {"velocity_x": 3, "h": 3}, indices=("velocity_x",))
    assert got["velocity_x"].tolist() == [0, 3, 6] and got["velocity_x"].dtype.kind == "i"
    assert got["h"].tolist() == [0.5, 1.0, 2.0]
    with pytest.raises(FieldFileError, match="'velocity_x' has 3 values, expected 4"):
        fields.read_binary_arrays(f, {"velocity_x": 4, "h": 3})
    with pytest.raises(FieldFileError, match="'pressure' missing"):
        fields.read_binary_arrays(f, {"velocity_x": 3, "h": 3, "pressure": 3})
    with pytest.raises(FieldFileError, match="32 bytes after its last array"):
        fields.read_binary_arrays(f, {"velocity_x": 3})
    with pytest.raises(FieldFileError, match="not indices"):
        fields.read_binary_arrays(f, {"velocity_x": 3, "h": 3}, indices=("h",))
    f.write_bytes(f.read_bytes()[:-8])
    with pytest.raises(FieldFileError, match="'h' has 2 of 3 values"):
        fields.read_binary_arrays(f, {"velocity_x": 3, "h": 3})
    f.write_bytes(_binary([0, 1, np.nan]))
    with pytest.raises(FieldFileError):
        fields.read_binary_arrays(f, {"velocity_x": 3})
    f.write_bytes(b"")
    with pytest.raises(FieldFileError, match="empty"):
        fields.read_binary_arrays(f, {"velocity_x": 3})


def test_scalars_round_trip_every_digit_and_links_share_content(tmp_path):
    values = {"v_structure_l2": 0.007643849478826821, "reused": 1.0, "force_x": -150.20155833846275}
    fields.write_scalars(tmp_path / "s.scalars", values)
    assert fields.read_scalars(tmp_path / "s.scalars") == values
    (tmp_path / "a.txt").write_text("2\n1 2\n")
    (tmp_path / "b.txt").write_text("stale")
    files.link_or_copy(tmp_path / "a.txt", tmp_path / "b.txt")
    assert fields.read_array(tmp_path / "b.txt").tolist() == [1.0, 2.0]


def _write_bfstream(path, values):
    """An array as FreeFEM's bfstream `f << u[]` writes it: the count (int64), then the values (float64)."""
    values = np.asarray(values, dtype="<f8").ravel()
    path.write_bytes(np.array([values.size], dtype="<i8").tobytes() + values.tobytes())


def test_binary_arrays_round_trip_and_refuse_truncation_and_nan(tmp_path):
    values = np.array([0.1, -2.5e-300, 7.0, 1 / 3])
    f = tmp_path / "flow.bin"
    _write_bfstream(f, values)
    assert f.stat().st_size == 8 + 8 * 4
    assert np.array_equal(fields.read_binary_array(f, expected=4), values)
    with pytest.raises(FieldFileError, match="expected 5"):
        fields.read_binary_array(f, expected=5)
    f.write_bytes(f.read_bytes()[:-3])
    with pytest.raises(FieldFileError, match="truncated"):
        fields.read_binary_array(f)
    _write_bfstream(f, np.array([1.0, np.nan]))
    with pytest.raises(NonFiniteFieldError):
        fields.read_binary_array(f)
    with pytest.raises(FieldFileError, match="missing"):
        fields.read_binary_array(tmp_path / "none.bin")


def test_named_arrays_and_truncation(tmp_path):
    # the 3D fluid step's flow3d.txt
    (tmp_path / "f.txt").write_text("vx\n3\n1 2 3\np\n2\n0 1\n")
    got = fields.read_named_arrays(tmp_path / "f.txt")
    assert list(got) == ["vx", "p"] and got["p"].tolist() == [0, 1]
    (tmp_path / "g.txt").write_text("vx\n3\n1 2 3\np\n2\n0\n")
    with pytest.raises(FieldFileError, match="truncated"):
        fields.read_named_arrays(tmp_path / "g.txt")
