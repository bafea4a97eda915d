"""Calibration files: scapecap YAML, Anipose TOML, EasyMocap; round trips, mm detection, malformed files."""

import cv2
import numpy as np
import pytest
import yaml

from scapecap.errors import InputError
from scapecap.geometry.camera import intrinsics, look_at
from scapecap.io.calibration import (find_calibration, read_calibration, read_calibration_toml,
                                     read_calibration_with_metadata, toml_text, write_calibration)


def rig():
    rng = np.random.default_rng(3)
    cams = []
    for i, name in enumerate(["cam2", "cam10", "cam1"]):  # order must survive: never sorted
        a = 2 * np.pi * i / 3
        eye = [3 * np.cos(a), 3 * np.sin(a), 2.0 + 0.1 * i]
        K = intrinsics(*rng.uniform(480, 520, 2), *rng.uniform([310, 230], [330, 250]))
        cams.append(look_at(name, (640, 480), K, eye, (0.1, 0.0, 1.0), dist=rng.normal(0, 0.05, 5)))
    return cams


def assert_same(a, b, exact=False):
    assert [c.name for c in a] == [c.name for c in b]
    for x, y in zip(a, b):
        assert x.size_wh == y.size_wh
        for f in ("K", "dist", "R", "t"):
            if exact:
                np.testing.assert_array_equal(getattr(x, f), getattr(y, f), err_msg=f)
            else:
                np.testing.assert_allclose(getattr(x, f), getattr(y, f), rtol=0, atol=1e-12, err_msg=f)


def test_yaml_round_trip_exact(tmp_path):
    cams = rig()
    p = write_calibration(tmp_path / "calibration.yaml", cams, {"note": "x", "rms": 0.1})
    back, md = read_calibration_with_metadata(p)
    assert_same(cams, back, exact=True)
    assert md == {"note": "x", "rms": 0.1}
    doc = yaml.safe_load(p.read_text())
    assert doc["format_version"] == 1 and doc["units"] == "m"
    assert [c["name"] for c in doc["cameras"]] == ["cam2", "cam10", "cam1"]


def test_toml_round_trip(tmp_path):
    cams = rig()
    p = write_calibration(tmp_path / "calibration.toml", cams)
    assert "[cam_0]" in p.read_text()
    assert_same(cams, read_calibration(p))


def test_easymocap_round_trip(tmp_path):
    cams = rig()
    write_calibration(tmp_path / "intri.yml", cams)
    assert (tmp_path / "extri.yml").is_file()
    assert_same(cams, read_calibration(tmp_path / "intri.yml"))
    assert_same(cams, read_calibration(tmp_path / "extri.yml"))


def test_cross_format_chain(tmp_path):
    cams = rig()
    write_calibration(tmp_path / "a.toml", cams)
    write_calibration(tmp_path / "e" / "intri.yml", read_calibration(tmp_path / "a.toml"))
    write_calibration(tmp_path / "b.yaml", read_calibration(tmp_path / "e" / "intri.yml"))
    assert_same(cams, read_calibration(tmp_path / "b.yaml"))


def test_easymocap_without_sizes_uses_lookup(tmp_path):
    cams = rig()
    write_calibration(tmp_path / "intri.yml", cams)
    fs = cv2.FileStorage(str(tmp_path / "intri.yml"), cv2.FILE_STORAGE_WRITE)
    fs.write("names", [c.name for c in cams])
    for c in cams:
        fs.write(f"K_{c.name}", c.K)
        fs.write(f"dist_{c.name}", c.dist.reshape(1, -1))
    fs.release()
    with pytest.raises(InputError, match="image size unknown"):
        read_calibration(tmp_path / "intri.yml")
    back = read_calibration(tmp_path / "intri.yml", size_lookup=lambda n: (640, 480))
    assert_same(cams, back)


@pytest.mark.parametrize("name, key", [("calibration.yaml", "image_size"), ("calibration.toml", "size")])
def test_yaml_and_toml_without_image_sizes_take_them_from_the_frames(tmp_path, name, key):
    cams = rig()
    p = write_calibration(tmp_path / name, cams)
    text = p.read_text()
    if name.endswith(".yaml"):
        doc = yaml.safe_load(text)
        for c in doc["cameras"]:
            del c["image_size"]
        p.write_text(yaml.safe_dump(doc))
    else:
        p.write_text("\n".join(line for line in text.splitlines() if not line.startswith("size ")))
    with pytest.raises(InputError, match=f"missing key '{key}'"):
        read_calibration(p)
    asked = []
    back = read_calibration(p, size_lookup=lambda n: asked.append(n) or (640, 480))
    assert_same(cams, back)
    assert asked == [c.name for c in cams]


def test_toml_with_rotation_matrices(tmp_path):
    cams = rig()
    p = write_calibration(tmp_path / "calibration.toml", cams)
    lines = []
    for line in p.read_text().splitlines():
        if line.startswith("rotation = "):
            rvec = np.array(eval(line.split("=", 1)[1]))  # noqa: S307 - our own file
            line = "rotation = " + str(cv2.Rodrigues(rvec)[0].tolist())
        lines.append(line)
    p.write_text("\n".join(lines))
    back = read_calibration(p)
    for a, b in zip(cams, back):
        np.testing.assert_allclose(a.R, b.R, atol=1e-12)
    p.write_text(p.read_text().replace("rotation = [[", "rotation = [[2.0, 0.0, 0.0], [", 1))
    with pytest.raises(InputError, match="rotation"):
        read_calibration(p)


def test_toml_in_millimetres_detected(tmp_path):
    cams = rig()
    text = toml_text([c.replace(t=c.t * 1000) for c in cams])
    p = tmp_path / "calibration.toml"
    p.write_text(text)
    assert_same(cams, read_calibration(p))  # centres ~3000 units from the origin: millimetres
    as_m, _ = read_calibration_toml(p, units="m")
    np.testing.assert_allclose(as_m[0].t, cams[0].t * 1000)


def test_yaml_in_millimetres(tmp_path):
    cams = rig()
    p = write_calibration(tmp_path / "c.yaml", cams)
    doc = yaml.safe_load(p.read_text())
    doc["units"] = "mm"
    for c in doc["cameras"]:
        c["t"] = [v * 1000 for v in c["t"]]
    p.write_text(yaml.safe_dump(doc))
    assert_same(cams, read_calibration(p))


def test_yaml_with_a_flat_K_a_rodrigues_R_a_column_t_and_no_dist(tmp_path):
    cams = rig()
    p = write_calibration(tmp_path / "c.yaml", cams)
    doc = yaml.safe_load(p.read_text())
    for c, cam in zip(doc["cameras"], cams):
        c["K"] = np.asarray(c["K"]).ravel().tolist()
        c["R"] = cv2.Rodrigues(cam.R)[0].ravel().tolist()
        c["t"] = [[v] for v in c["t"]]
    del doc["cameras"][0]["dist"]
    p.write_text(yaml.safe_dump(doc))
    back = read_calibration(p)
    for a, b in zip(cams, back):
        np.testing.assert_array_equal(a.K, b.K)
        np.testing.assert_allclose(a.R, b.R, atol=1e-12)
        np.testing.assert_array_equal(a.t, b.t)
    np.testing.assert_array_equal(back[0].dist, np.zeros(5))
    np.testing.assert_array_equal(back[1].dist, cams[1].dist)


def _yaml_doc(tmp_path):
    p = write_calibration(tmp_path / "calibration.yaml", rig())
    return p, yaml.safe_load(p.read_text())


def _edit(doc, path, value):
    d = doc
    for k in path[:-1]:
        d = d[k]
    if value is KeyError:
        del d[path[-1]]
    else:
        d[path[-1]] = value


@pytest.mark.parametrize("path, value, fragment", [
    (("cameras", 0, "K"), KeyError, "missing key 'K'"),
    (("cameras", 0, "R"), KeyError, "missing key 'R'"),
    (("cameras", 0, "t"), KeyError, "missing key 't'"),
    (("cameras", 0, "image_size"), KeyError, "missing key 'image_size'"),
    (("cameras", 0, "name"), KeyError, "cameras[0]: missing key 'name'"),
    (("cameras",), KeyError, "cameras"),
    (("format_version",), 3, "format_version"),
    (("units",), "inch", "units"),
    (("cameras", 0, "K"), [[500, 0, 320], [0, 500, 240]], "K must be (3, 3)"),
    (("cameras", 0, "K"), [["a", 0, 320], [0, 500, 240], [0, 0, 1]], "K: not a matrix"),
    (("cameras", 0, "R"), [[1, 0], [0, 1]], "R must be (3, 3)"),
    (("cameras", 0, "R"), [[1, 0, 0], [0, 1, 0], [0, 0, 1.2]], "R is not a rotation"),
    (("cameras", 0, "R"), [[1, 0, 0], [0, 1, 0], [0, 0, -1]], "R is not a rotation"),
    (("cameras", 0, "t"), [0.0, float("nan"), 1.0], "t must be 3 finite"),
    (("cameras", 0, "t"), [0.0, 1.0], "t must be 3"),
    (("cameras", 0, "K"), [[float("nan"), 0, 320], [0, 500, 240], [0, 0, 1]], "K contains NaN"),
    (("cameras", 0, "dist"), [0.1, 0.2, 0.3], "dist must have one of"),
    (("cameras", 0, "image_size"), [640], "image size"),
    (("cameras", 1, "name"), "cam2", "duplicate camera name 'cam2'"),
    (("cameras",), [], "no cameras"),
])
def test_malformed_yaml_names_file_and_field(tmp_path, path, value, fragment):
    p, doc = _yaml_doc(tmp_path)
    _edit(doc, path, value)
    p.write_text(yaml.safe_dump(doc))
    with pytest.raises(InputError) as e:
        read_calibration(p)
    msg = str(e.value)
    assert str(p) in msg and fragment in msg, msg
    assert "\n" not in msg


def test_malformed_yaml_syntax_and_missing(tmp_path):
    p = tmp_path / "calibration.yaml"
    p.write_text("cameras: [\n")
    with pytest.raises(InputError, match="not valid YAML"):
        read_calibration(p)
    with pytest.raises(InputError, match="not found"):
        read_calibration(tmp_path / "nope.yaml")
    with pytest.raises(InputError, match="unknown calibration format"):
        (tmp_path / "c.ini").write_text("[cam0]")
        read_calibration(tmp_path / "c.ini")
    (tmp_path / "c.json").write_text('{"cameras": [')
    with pytest.raises(InputError, match="c.json: not valid JSON"):
        read_calibration(tmp_path / "c.json")


@pytest.mark.parametrize("key, value, fragment", [
    ("matrix", None, "missing key 'matrix'"),
    ("rotation", None, "missing key 'rotation'"),
    ("size", None, "missing key 'size'"),
    ("rotation", "[1.0, 2.0]", "rotation must be 3 finite numbers"),
    ("rotation", "[1.0, nan, 2.0]", "rotation must be 3 finite numbers"),
    ("matrix", "[[1.0, 0.0], [0.0, 1.0]]", "K must be (3, 3)"),
    ("name", '"cam2"', "duplicate camera name"),
])
def test_malformed_toml(tmp_path, key, value, fragment):
    text = toml_text(rig())
    head, rest = text.split("[cam_1]")
    body, tail = rest.split("[cam_2]")
    lines = [ln for ln in body.splitlines() if not ln.startswith(f"{key} =")]
    if value is not None:
        lines.insert(1, f"{key} = {value}")
    p = tmp_path / "calibration.toml"
    p.write_text(head + "[cam_1]" + "\n".join(lines) + "\n[cam_2]" + tail)
    with pytest.raises(InputError) as e:
        read_calibration(p)
    assert str(p) in str(e.value) and fragment in str(e.value), str(e.value)


def test_malformed_toml_syntax(tmp_path):
    p = tmp_path / "calibration.toml"
    p.write_text("[cam_0\n")
    with pytest.raises(InputError, match="not valid TOML"):
        read_calibration(p)


def test_malformed_easymocap(tmp_path):
    cams = rig()
    write_calibration(tmp_path / "intri.yml", cams)
    fs = cv2.FileStorage(str(tmp_path / "extri.yml"), cv2.FILE_STORAGE_WRITE)
    fs.write("names", [c.name for c in cams])
    fs.write("Rot_cam2", cams[0].R)
    fs.release()
    with pytest.raises(InputError, match=r"extri.yml: missing key 'T_cam2'"):
        read_calibration(tmp_path / "intri.yml")
    (tmp_path / "extri.yml").unlink()
    with pytest.raises(InputError, match="extri.yml: file not found"):
        read_calibration(tmp_path / "intri.yml")


def test_write_to_folder_is_an_error(tmp_path):
    with pytest.raises(InputError, match="is a folder"):
        write_calibration(tmp_path, rig())


def test_find_calibration_in_parent(tmp_path):
    studio = tmp_path / "studio"
    take = studio / "day1" / "take01"
    take.mkdir(parents=True)
    write_calibration(studio / "calibration.yaml", rig())
    assert find_calibration(take) == (studio / "calibration.yaml").resolve()
    write_calibration(take / "calibration.toml", rig())
    assert find_calibration(take) == (take / "calibration.toml").resolve()
    with pytest.raises(InputError, match="no calibration"):
        find_calibration(tmp_path / "elsewhere")


def test_json_round_trip_and_found_in_a_take(tmp_path):
    cams = rig()
    write_calibration(tmp_path / "calibration.json", cams, {"note": "json"})
    got, meta = read_calibration_with_metadata(tmp_path / "calibration.json")
    assert_same(cams, got)
    assert meta == {"note": "json"}
    assert find_calibration(tmp_path) == (tmp_path / "calibration.json").resolve()


def test_json_of_another_tool_names_and_mapping(tmp_path):
    """No format_version, cameras as a mapping in file order, other field names, width + height."""
    import json

    cams = rig()
    doc = {"units": "mm", "cameras": {
        c.name: {"camera_matrix": c.K.ravel().tolist(), "distortion_coefficients": c.dist.tolist(),
                 "rvec": cv2.Rodrigues(c.R)[0].ravel().tolist(), "tvec": (1000 * c.t).tolist(),
                 "width": c.size_wh[0], "height": c.size_wh[1]} for c in cams}}
    p = tmp_path / "cams.json"
    p.write_text(json.dumps(doc))
    got = read_calibration(p)
    assert [c.name for c in got] == ["cam2", "cam10", "cam1"]
    for a, b in zip(got, cams):
        assert a.size_wh == b.size_wh
        np.testing.assert_allclose(a.K, b.K, atol=1e-12)
        np.testing.assert_allclose(a.dist, b.dist, atol=1e-12)
        np.testing.assert_allclose(a.R, b.R, atol=1e-9)
        np.testing.assert_allclose(a.t, b.t, atol=1e-9)
    del doc["cameras"]["cam10"]["tvec"]
    p.write_text(json.dumps(doc))
    with pytest.raises(InputError, match=r"cams.json: camera 'cam10': missing key 't'"):
        read_calibration(p)


def test_one_opencv_storage_file_with_intrinsics_and_extrinsics(tmp_path):
    cams = rig()
    fs = cv2.FileStorage(str(tmp_path / "calibration.yml"), cv2.FILE_STORAGE_WRITE)
    fs.write("names", [c.name for c in cams])
    for c in cams:
        fs.write(f"K_{c.name}", c.K)
        fs.write(f"dist_{c.name}", c.dist.reshape(1, -1))
        fs.write(f"W_{c.name}", c.width)
        fs.write(f"H_{c.name}", c.height)
        fs.write(f"Rot_{c.name}", c.R)
        fs.write(f"T_{c.name}", c.t.reshape(3, 1))
    fs.release()
    assert find_calibration(tmp_path) == (tmp_path / "calibration.yml").resolve()
    assert_same(cams, read_calibration(tmp_path / "calibration.yml"))
    # intrinsics only: the extrinsics come from extri.yml beside it
    write_calibration(tmp_path / "intri.yml", cams)
    (tmp_path / "intri.yml").rename(tmp_path / "lens.yml")
    assert_same(cams, read_calibration(tmp_path / "lens.yml"))


def _assert_cameras_close(got, cams, atol=1e-9):
    assert [c.name for c in got] == [c.name for c in cams]
    for a, b in zip(got, cams):
        assert a.size_wh == b.size_wh
        for f in ("K", "dist", "R", "t"):
            np.testing.assert_allclose(getattr(a, f), getattr(b, f), rtol=0, atol=atol, err_msg=f"{a.name} {f}")


def _rt(c):
    return np.hstack([c.R, c.t[:, None]])


@pytest.mark.parametrize("how", ["P", "-P scaled", "extrinsic 4x4", "RT 3x4", "camera_to_world", "center",
                                 "intrinsics mapping", "fx in the entry"])
def test_json_cameras_in_other_tools_terms(tmp_path, how):
    """A camera as a projection matrix (any scale and sign), an extrinsic or pose matrix, R with
    the centre, or intrinsics as fx fy cx cy: the same cameras as the format's K, R, t."""
    import json

    cams = rig()
    entries = []
    for c in cams:
        e = {"name": c.name, "image_size": list(c.size_wh), "dist": c.dist.tolist()}
        if how.startswith("P") or how.startswith("-P"):
            P = c.K @ _rt(c) * (1.0 if how == "P" else -3.7)
            e["P"] = P.tolist()
        else:
            e["K"] = c.K.tolist()
            if how == "extrinsic 4x4":
                e["extrinsic"] = np.vstack([_rt(c), [0, 0, 0, 1]]).tolist()
            elif how == "RT 3x4":
                e["RT"] = _rt(c).ravel().tolist()
            elif how == "camera_to_world":
                e["camera_to_world"] = np.vstack([np.hstack([c.R.T, c.center[:, None]]), [0, 0, 0, 1]]).tolist()
            elif how == "center":
                e["R"], e["center"] = c.R.tolist(), c.center.tolist()
            else:
                e["R"], e["t"] = c.R.tolist(), c.t.tolist()
                del e["K"]
                k = {"fx": c.K[0, 0], "fy": c.K[1, 1], "cx": c.K[0, 2], "cy": c.K[1, 2]}
                if how == "intrinsics mapping":
                    e["intrinsics"] = k
                else:
                    e.update(k)
        entries.append(e)
    p = tmp_path / "calibration.json"
    p.write_text(json.dumps({"cameras": entries}))
    _assert_cameras_close(read_calibration(p), cams)


def test_decompose_projection_gives_a_rotation_and_positive_focals():
    from scapecap.io.calibration import decompose_projection

    for c in rig():
        for s in (1.0, -0.01, 250.0):
            K, R, t = decompose_projection(s * c.K @ _rt(c))
            np.testing.assert_allclose(K, c.K, atol=1e-8)
            np.testing.assert_allclose(R, c.R, atol=1e-10)
            np.testing.assert_allclose(t, c.t, atol=1e-10)
            assert np.linalg.det(R) > 0
    with pytest.raises(ValueError, match="singular"):
        decompose_projection(np.zeros((3, 4)))


def test_json_of_cameras_alone_in_millimetres_without_units(tmp_path):
    """A document that is only the cameras (a list, or a mapping of names), with t in mm and no
    ``units``: millimetres detected as for TOML."""
    import json

    cams = rig()
    as_list = [{"name": c.name, "image_size": list(c.size_wh), "K": c.K.tolist(), "dist": c.dist.tolist(),
                "R": c.R.tolist(), "t": (1000 * c.t).tolist()} for c in cams]
    p = tmp_path / "calibration.json"
    p.write_text(json.dumps(as_list))
    _assert_cameras_close(read_calibration(p), cams)
    p.write_text(json.dumps({e.pop("name"): e for e in as_list}))
    _assert_cameras_close(read_calibration(p), cams)


@pytest.mark.parametrize("entry, fragment", [
    ({"P": [[1, 2, 3, 4]] * 3}, "P: the projection matrix's left 3x3 block is singular"),
    ({"P": [1, 2, 3]}, "P: expected a 3x4 matrix"),
    ({"K": [[500, 0, 320], [0, 500, 240], [0, 0, 1]], "extrinsic": [[1, 0, 0], [0, 1, 0]]},
     "extrinsic: expected a 3x4 or 4x4 matrix"),
    ({"intrinsics": {"fx": 500, "cy": 240}, "R": [0, 0, 0], "t": [0, 0, 3]}, "intrinsics: missing key 'cx'"),
    ({"K": [[500, 0, 320], [0, 500, 240], [0, 0, 1]], "R": [0, 0, 0]}, "missing key 't'"),
])
def test_malformed_cameras_in_other_tools_terms(tmp_path, entry, fragment):
    import json

    p = tmp_path / "calibration.json"
    p.write_text(json.dumps({"cameras": [{"name": "c0", "image_size": [640, 480], **entry}]}))
    with pytest.raises(InputError, match=r"calibration.json: camera 'c0': " + fragment.replace("(", r"\(")):
        read_calibration(p)


def test_json_as_cmu_panoptic_writes_it_in_centimetres(tmp_path):
    """``resolution``, ``distCoef``, t as a column, in cm and no ``units``: read in metres."""
    import json

    cams = rig()
    doc = {"calibDataSource": "x", "cameras": [
        {"name": c.name, "type": "hd", "resolution": list(c.size_wh), "K": c.K.tolist(), "distCoef": c.dist.tolist(),
         "R": c.R.tolist(), "t": (100 * c.t[:, None]).tolist()} for c in cams]}
    p = tmp_path / "calibration.json"
    p.write_text(json.dumps(doc))
    _assert_cameras_close(read_calibration(p), cams)
    doc["units"] = "cm"
    p.write_text(json.dumps(doc))
    _assert_cameras_close(read_calibration(p), cams)


def _write_storage(path, cams, intrinsics=True, extrinsics=True):
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.write("names", [c.name for c in cams])
    for c in cams:
        if intrinsics:
            fs.write(f"K_{c.name}", c.K)
            fs.write(f"dist_{c.name}", c.dist.reshape(1, -1))
            fs.write(f"W_{c.name}", c.width)
            fs.write(f"H_{c.name}", c.height)
        if extrinsics:
            fs.write(f"R_{c.name}", cv2.Rodrigues(c.R)[0])
            fs.write(f"T_{c.name}", c.t.reshape(3, 1))
    fs.release()


def test_opencv_storage_xml(tmp_path):
    """FileStorage XML: one file holding both (found as calibration.xml), or intri.xml + extri.xml."""
    cams = rig()
    _write_storage(tmp_path / "calibration.xml", cams)
    assert find_calibration(tmp_path) == (tmp_path / "calibration.xml").resolve()
    _assert_cameras_close(read_calibration(tmp_path / "calibration.xml"), cams, atol=1e-12)
    split = tmp_path / "split"
    split.mkdir()
    _write_storage(split / "intri.xml", cams, extrinsics=False)
    _write_storage(split / "extri.xml", cams, intrinsics=False)
    assert find_calibration(split) == (split / "intri.xml").resolve()
    for name in ("intri.xml", "extri.xml"):
        _assert_cameras_close(read_calibration(split / name), cams, atol=1e-12)
    (tmp_path / "other.xml").write_text("<cameras/>")
    with pytest.raises(InputError, match="other.xml: unknown calibration format"):
        read_calibration(tmp_path / "other.xml")


def test_image_size_as_a_mapping_and_easymocap_in_millimetres(tmp_path):
    import json

    cams = rig()
    doc = {"cameras": [{"name": c.name, "image_size": {"width": c.width, "height": c.height}, "K": c.K.tolist(),
                        "dist": c.dist.tolist(), "R": c.R.tolist(), "t": c.t.tolist()} for c in cams]}
    (tmp_path / "calibration.json").write_text(json.dumps(doc))
    _assert_cameras_close(read_calibration(tmp_path / "calibration.json"), cams)
    doc["cameras"][0]["image_size"] = {"width": 640}
    (tmp_path / "calibration.json").write_text(json.dumps(doc))
    with pytest.raises(InputError, match="camera 'cam2': image_size: expected"):
        read_calibration(tmp_path / "calibration.json")
    in_mm = [c.replace(t=1000 * c.t) for c in cams]
    _write_storage(tmp_path / "intri.yml", in_mm, extrinsics=False)
    _write_storage(tmp_path / "extri.yml", in_mm, intrinsics=False)
    _assert_cameras_close(read_calibration(tmp_path / "intri.yml"), cams)
