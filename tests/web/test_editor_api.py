"""The editor's JSON API for avatars, against a real `tsuya serve` (no browser): scenes of
the demo avatar (made by the project's own code, so these run without ../shared) and of
uploads, what they say about the mesh, picking against `Scene.piece_at`, layers added and
left out, errors that name the layer and field, the saved scene as a job `tsuya render`
reads and renders as the preview showed it, and what makes the live renderer rebuild."""

from __future__ import annotations

import io
import json
import zipfile

import numpy as np
import pytest
from PIL import Image

from tests.support.avatars import godette
from tests.web.support import BATCH_TOL_FRACTION, BATCH_TOL_MAX, at_settings


def layer_state(sl: dict, **change) -> dict:
    """The page's state of a scene layer, from its starting values."""
    keys = ("name", "gamma", "center", "proxy", "footprint", "intensity", "interpolation")
    st = {k: sl[k] for k in keys} | {
        "v_range": sl["v_range"],
        "shape_by": sl["shape_by"],
        "keys": sl["keys"],
        "position": sl["position"],
        "mask": {
            "materials": (sl["mask"] or {}).get("materials", []),
            "parts": (sl["mask"] or {}).get("parts", []),
            "pieces": (sl["mask"] or {}).get("pieces", []),
        },
    }
    return st | change


def page_state(sc: dict, **change) -> dict:
    st = {
        "view": sc["view"],
        "light": sc["light"],
        "camera": sc["camera"],
        "turn": sc["turn"],
        "resolution": 128,
        "layers": [layer_state(sl) for sl in sc["layers"]],
    }
    return st | change


def render(client, sc, state) -> tuple[np.ndarray, dict]:
    r = client.post(f"/ui/api/scenes/{sc['id']}/render", json=state)
    assert r.status_code == 200, r.text
    return np.asarray(Image.open(io.BytesIO(r.content)).convert("RGBA")), json.loads(
        r.headers["X-Tsuya-Frame"]
    )


@pytest.fixture(scope="module")
def avatar(client):
    r = client.post("/ui/api/scenes/demo", params={"which": "avatar_vrm1"})
    assert r.status_code == 201, r.text
    return r.json()


def test_demo_avatar_scene(client, avatar):
    mi = avatar["mesh_info"]
    assert mi["vrm"]["version"] == "1.0" and mi["vrm"]["meta"]["title"] == "Tsuya demo avatar"
    assert mi["humanoid"] and "head" in mi["bones"]
    assert {m["name"] for m in mi["materials"]} >= {"Hair", "HairCards", "Iris", "Lashes"}
    assert [p["id"] for p in mi["pieces"]] == list(range(len(mi["pieces"])))
    assert [(x["name"], x["mask"]) for x in avatar["layers"]] == [
        ("hair_band", {"materials": ["Hair"]}),
        ("eye_l", {"parts": ["EyeL_1"]}),
        ("eye_r", {"parts": ["EyeR_1"]}),
    ]
    img, info = render(client, avatar, page_state(avatar))
    assert img[..., 3].mean() > 20 and info["rebuilt"] is True
    assert info["camera"]["distance"] > 0 and len(info["shapes"]) == 3


def test_an_uploaded_avatar_says_what_it_is(client):
    vrm = godette()
    with open(vrm, "rb") as fh:
        r = client.post("/ui/api/scenes", files={"mesh": (vrm.name, fh)})
    assert r.status_code == 201, r.text
    sc = r.json()
    meta = sc["mesh_info"]["vrm"]["meta"]
    assert (meta["title"], meta["authors"], meta["license"]) == (
        "Low-Poly Godette",
        ["SirRichard94"],
        "CC_BY",
    )
    assert (meta["commercial_use"], meta["redistribution"]) == ("allowed", True)
    assert sc["mesh_info"]["turn"] == 180.0 and sc["view"]["rx"] == -5.0


def test_an_uploaded_texture_keeps_its_aspect(client, service, avatar, tmp_path):
    mesh = service.storage / "ui" / "demo-assets" / "avatar_vrm0.vrm"
    Image.new("RGBA", (200, 50), (255, 255, 255, 255)).save(tmp_path / "streak.png")
    with open(mesh, "rb") as fh, open(tmp_path / "streak.png", "rb") as th:
        r = client.post("/ui/api/scenes", files={"mesh": (mesh.name, fh), "texture": ("x.png", th)})
    assert r.status_code == 201, r.text
    (layer,) = r.json()["layers"]
    assert layer["name"] == "x" and layer["footprint"] == [0.3, 0.15]


def test_pick_is_the_scene_ray_cast(client, service, avatar):
    from tsuya.rendering.frame import frame_inputs
    from tsuya.scene import build_scene
    from tsuya.sequence import FrameAngles
    from tsuya.spec import parse_spec
    from tsuya.web.jobspec import scene_spec
    from tsuya.web.routes import EditorState

    st = page_state(avatar)
    job = parse_spec(
        scene_spec(avatar, EditorState.model_validate(st).as_state()),
        service.storage / "ui" / "scenes" / avatar["id"],
    )
    sc = build_scene(job)
    f = FrameAngles(0, (st["view"]["rx"], st["view"]["ry"]), (st["light"]["rx"], st["light"]["ry"]))
    cam = frame_inputs(job, sc, f).camera
    ys, xs = np.mgrid[0:128:4, 0:128:4] + 0.5
    ids = sc.piece_at(cam, xs, ys)
    seen = [int(p) for p in np.unique(ids) if p >= 0]
    assert len(seen) >= 5
    for p in seen[:5]:
        y, x = np.argwhere(ids == p)[0]
        r = client.post(
            f"/ui/api/scenes/{avatar['id']}/pick",
            json={"state": st, "x": float(xs[y, x]), "y": float(ys[y, x])},
        )
        assert r.status_code == 200, r.text
        piece = avatar["mesh_info"]["pieces"][p]
        assert r.json() == {
            "piece": p,
            "part": piece["part"],
            "material": piece["material"],
            "faces": piece["faces"],
        }
    r = client.post(f"/ui/api/scenes/{avatar['id']}/pick", json={"state": st, "x": 0.5, "y": 0.5})
    assert r.json() == {"piece": -1}
    r = client.post(f"/ui/api/scenes/{avatar['id']}/pick", json={"state": st, "x": 400, "y": 3})
    assert r.status_code == 422 and r.json()["field"] == "x"


def test_layers_added_and_left_out(client):
    sc = client.post("/ui/api/scenes/demo", params={"which": "avatar_vrm0"}).json()
    for _ in range(2):
        r = client.post(f"/ui/api/scenes/{sc['id']}/layers", params={"stock": "sparkle"})
        assert r.status_code == 201, r.text
    sc = r.json()
    assert [x["name"] for x in sc["layers"]] == [
        "hair_band",
        "eye_l",
        "eye_r",
        "sparkle",
        "sparkle_2",
    ]
    img = io.BytesIO()
    Image.new("RGBA", (64, 64), (255, 255, 255, 255)).save(img, "PNG")
    r = client.post(
        f"/ui/api/scenes/{sc['id']}/layers", files={"texture": ("9 star.png", img.getvalue())}
    )
    assert r.status_code == 201 and r.json()["layers"][-1]["name"] == "h_9_star"
    r = client.post(f"/ui/api/scenes/{sc['id']}/layers", params={"stock": "glitter"})
    assert r.status_code == 422 and r.json()["field"] == "stock"
    # the page's layers are matched by name: any of the scene's, in any order
    st = page_state(sc, layers=[layer_state(sc["layers"][4]), layer_state(sc["layers"][0])])
    _, info = render(client, sc, st)
    assert len(info["positions"]) == 2
    st["layers"][0]["name"] = "nope"
    r = client.post(f"/ui/api/scenes/{sc['id']}/render", json=st)
    assert r.status_code == 422 and r.json()["field"] == "layers[0].name"
    assert "hair_band, eye_l" in r.json()["reason"]


def test_errors_name_the_layer_and_field(client, avatar):
    def error(layer: int, **change):
        st = page_state(avatar)
        st["layers"][layer].update(change)
        r = client.post(f"/ui/api/scenes/{avatar['id']}/render", json=st)
        assert r.status_code == 422, r.text
        return r.json()

    e = error(0, mask={"pieces": [999]})
    assert e["field"] == "hair_band.mask.pieces[0]" and "pieces 0..20" in e["reason"]
    e = error(1, mask={"materials": ["Glass"]})
    assert e["field"] == "eye_l.mask.materials[0]" and "HairCards" in e["reason"]
    e = error(2, proxy="sphere", center="tail")
    assert e["field"] == "eye_r.center" and "tail" in e["reason"]  # a sphere about O: center
    e = error(0, keys=[{"view": {}, "light": {}, "u": 0.5, "v": 0.3, "opacity": 2}])
    assert e["field"] == "hair_band.keys.keys[0].opacity"


def test_saved_scene_renders_as_previewed(client, service, avatar, tmp_path):
    from tsuya.rendering.batch import render_job
    from tsuya.spec import KeyFile, load_job, parse_spec

    key = lambda ry, u, **shape: {
        "view": {"rx": -5, "ry": ry},
        "light": {"rx": -30, "ry": 30},
        "u": u,
        "v": 0.55,
        **shape,
    }
    st = page_state(avatar, resolution=96)
    st["layers"][0]["keys"] = [key(-20, 0.45), key(20, 0.55)]
    st["layers"][1]["keys"] = [
        key(-20, 0.6, rotation=30, scale=[1.5, 1]),
        key(20, 0.5, opacity=0.5),
    ]
    st["layers"][0]["proxy"] = "ellipsoid"
    seq = {"kind": "turntable", "frames": 3, "start": -20, "degrees": 40, "endpoint": True}
    r = client.post(
        f"/ui/api/scenes/{avatar['id']}/save", json={"state": st, "sequence": seq, "name": "av"}
    )
    assert r.status_code == 200, r.text
    with zipfile.ZipFile(io.BytesIO(r.content)) as z:
        assert "av/assets/avatar_vrm1.vrm" in z.namelist()
        z.extractall(tmp_path)
    job = load_job(tmp_path / "av" / "job.json")
    assert job.spec.highlights[0].proxy.kind == "ellipsoid"
    for h in job.spec.highlights:
        kf = KeyFile.model_validate_json((tmp_path / "av" / "keys" / f"{h.name}.json").read_text())
        assert kf == h.keys
    shown, info = render(client, avatar, st | {"view": {"rx": -5, "ry": 0}})  # frame 1
    assert info["shapes"][1]["rotation"] != 0 and info["shapes"][1]["opacity"] < 1
    # the saved job is at the defaults, the preview a draft of it (docs/accuracy.md): at
    # the draft's settings the batch frame is the preview
    saved = json.loads((tmp_path / "av" / "job.json").read_text())
    job = parse_spec(at_settings(saved, info["settings"]), tmp_path / "av", sandbox=False)
    m = render_job(job, frames=[2], out_dir=tmp_path / "out")  # frame 2: ry 0
    png = np.asarray(Image.open(tmp_path / "out" / m["frames"][0]["files"]["png"]).convert("RGBA"))
    d = np.abs(png.astype(int) - shown.astype(int))
    assert d.max() <= BATCH_TOL_MAX and (d > 0).mean() <= BATCH_TOL_FRACTION, (
        d.max(),
        (d > 0).mean(),
    )
    # a scene that would not render is not handed out; the error names the layer
    save = lambda st: client.post(
        f"/ui/api/scenes/{avatar['id']}/save", json={"state": st, "sequence": seq, "name": "av"}
    )
    st["layers"][2]["proxy"] = "ellipsoid"  # an ellipsoid on a flat iris: no volume to fit
    r = save(st)
    assert r.status_code == 422 and r.json()["field"] == "eye_r.proxy", r.text
    st["layers"][2]["proxy"] = "auto"
    st["layers"][0]["keys"].append(key(-20, 0.9))  # a second u at one Δry
    r = save(st)
    assert r.status_code == 422 and r.json()["field"] == "hair_band.keys", r.text
    assert "dry=" in r.json()["reason"]


def test_what_rebuilds(client, avatar):
    """Camera distance, target and fov are per frame; framing, the turn and a rotated
    footprint (its shader variant) are built."""
    st = page_state(avatar)
    a, _ = render(client, avatar, st)
    for cam in ({"distance": 4.0}, {"target": [0, 1.2, 0]}, {"fov": 20}):
        img, info = render(client, avatar, st | {"camera": st["camera"] | cam})
        assert info["rebuilt"] is False and np.abs(img.astype(int) - a).max() > 10, cam
    for change in ({"camera": st["camera"] | {"frame": "full"}}, {"turn": 90}):
        _, info = render(client, avatar, st | change)
        assert info["rebuilt"] is True, change
    p = st | {"override": {"layer": 0, "u": 0.5, "v": 0.35}}
    _, info = render(client, avatar, p)
    assert info["rebuilt"] is False and info["positions"][0] == [0.5, 0.35]
    img, info = render(client, avatar, p | {"override": p["override"] | {"rotation": 40}})
    assert info["rebuilt"] is True and info["shapes"][0]["rotation"] == 40
