"""The wedge as an OpenCue job (viscomelt.farm.opencue), written with OpenCue's own pyoutline and read back
with it: the serialised outline through `outline.load_outline`, the Cuebot job specification as XML. No
Cuebot server exists here, so nothing is submitted; the test checks the structure a farm would get: per good
row a simulate layer (one task over frames 1-12) and a surface layer over the same frames in chunks of 4
with a frame-by-frame dependency on it, and the exact commands (each one a user could run by hand).
"""

from __future__ import annotations

import xml.etree.ElementTree as ElementTree
from pathlib import Path

import outline
import outline.depend
from conftest import DATA

from viscomelt.farm import Wedge, write_outline


def test_the_outline_round_trips_through_pyoutline_with_layers_ranges_and_dependencies(tmp_path: Path) -> None:
    wedge = Wedge.from_file(DATA / "farm_wedge.toml")
    wedge.out = tmp_path / "wedge"
    # An outline loaded before (pyoutline's current one) keeps its layers and takes none of the wedge's.
    earlier = outline.Outline("earlier", current=True)
    path = write_outline(wedge, tmp_path / "wedge.outline.yaml", spec=tmp_path / "wedge.xml")
    assert outline.current_outline() is earlier and earlier.get_layers() == []
    outline.Outline.current = None
    job = outline.load_outline(str(path))

    assert job.get_name() == "viscomelt_farm_wedge"
    layers = {layer.get_name(): layer for layer in job.get_layers()}
    # "typo" is refused before anything runs; "tiny" is a valid scene that fails on the farm.
    rows = ["J_10", "J_1000", "tiny"]
    assert sorted(layers) == sorted(f"{row}_{kind}" for row in rows for kind in ("simulate", "surface"))
    for row in rows:
        directory = wedge.out / row
        cache = directory / ("melt.usd" if row == "J_10" else "melt.usda")
        simulate, surface = layers[f"{row}_simulate"], layers[f"{row}_surface"]
        assert (simulate.get_frame_range(), simulate.get_chunk_size()) == ("1-12", 12)
        assert (surface.get_frame_range(), surface.get_chunk_size()) == ("1-12", 4)
        assert simulate.get_arg("command") == ["viscomelt", "run", str(directory / "scene.toml"), "--resume", "--no-surface", "--quiet"]
        assert surface.get_arg("command") == [
            "viscomelt", "surface", str(cache), "--scene", str(directory / "scene.toml"), "--frames", "#FRAME_START#-#FRAME_END#", "--quiet",
        ]
        assert [(d.get_depend_on_layer().get_name(), d.get_type()) for d in surface.get_depends()] == [(f"{row}_simulate", outline.depend.DependType.FrameByFrame)]
        assert simulate.get_depends() == []
        assert (directory / "scene.toml").is_file()

    spec = ElementTree.parse(tmp_path / "wedge.xml").getroot()
    assert spec.findtext("show") == "viscomelt" and spec.find("job").get("name") == "viscomelt_farm_wedge"
    spec_layers = {layer.get("name"): layer for layer in spec.iter("layer")}
    assert sorted(spec_layers) == sorted(layers)
    surface = spec_layers["J_1000_surface"]
    assert (surface.findtext("range"), surface.findtext("chunk")) == ("1-12", "4")
    assert surface.findtext("cmd") == f"viscomelt surface {wedge.out / 'J_1000' / 'melt.usda'} --scene {wedge.out / 'J_1000' / 'scene.toml'} --frames #FRAME_START#-#FRAME_END# --quiet"
    depends = [(d.get("type"), d.findtext("deplayer"), d.findtext("onlayer")) for d in spec.iter("depend")]
    assert sorted(depends) == sorted(("FRAME_BY_FRAME", f"{row}_surface", f"{row}_simulate") for row in rows)
