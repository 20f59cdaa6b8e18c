"""ShapeNet loaders on fixtures built here in the two public layouts."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from hggd_sim.errors import ConfigError
from hggd_sim.objects import shapenet
from hggd_sim.objects.prepare import prepare_source
from hggd_sim.objects.sets import resolve_objects


def _sem_fixture(root):
    models = root / "models-OBJ" / "models"
    models.mkdir(parents=True)
    # A 2 x 3 x 8 inch box modelled in inches, y up; and a 50 mm cube in millimetres, z up.
    trimesh.creation.box((2.0, 8.0, 3.0)).export(models / "abc123.obj")
    trimesh.creation.box((50.0, 50.0, 50.0)).export(models / "def456.obj")
    (root / "metadata.csv").write_text(
        "fullId,category,wnsynset,wnlemmas,up,front,unit,aligned.dims,name,tags\n"
        'wss.abc123,Box,n1,box,"0\\,1\\,0","0\\,0\\,1",0.0254,,a box,\n'
        'wss.def456,Cube,n2,cube,"0\\,0\\,1","0\\,-1\\,0",0.001,,a cube,\n'
    )


def test_shapenet_sem_uses_the_metadata_unit_and_up_axis(tmp_path):
    _sem_fixture(tmp_path)
    sources = resolve_objects(f"shapenet:{tmp_path}")
    assert [s.name for s in sources] == ["abc123", "def456"]
    box = prepare_source(sources[0])
    # Inches to metres, and the 8-inch model y axis is turned to world z.
    assert np.allclose(box.extents_m, [2 * 0.0254, 3 * 0.0254, 8 * 0.0254], atol=1e-6)
    cube = prepare_source(sources[1])
    assert np.allclose(cube.extents_m, [0.05, 0.05, 0.05], atol=1e-9)


def test_shapenet_sem_missing_metadata_row_is_a_clear_error(tmp_path):
    _sem_fixture(tmp_path)
    trimesh.creation.box((1, 1, 1)).export(tmp_path / "models-OBJ" / "models" / "zzz999.obj")
    with pytest.raises(ConfigError, match="zzz999"):
        resolve_objects(f"shapenet:{tmp_path}")


def test_shapenet_core_is_rescaled_to_a_graspable_size(tmp_path):
    # ShapeNetCore v2 normalises every model to a unit bounding-box diagonal, y up.
    dims = {"02876657/bottle1": (0.25, 0.9, 0.25), "03797390/mug1": (0.6, 0.5, 0.6)}
    for key, ext in dims.items():
        folder = tmp_path / key / "models"
        folder.mkdir(parents=True)
        ext = np.array(ext) / np.linalg.norm(ext)
        trimesh.creation.box(ext).export(folder / "model_normalized.obj")
    sources = resolve_objects(f"shapenet:{tmp_path}")
    assert [s.name for s in sources] == ["02876657_bottle1", "03797390_mug1"]
    lo, hi = shapenet.CORE_LONGEST_SIDE_M
    for source in sources:
        ext = prepare_source(source).extents_m
        assert ext.max() <= hi + 1e-9
        assert ext.min() <= shapenet.CORE_MAX_MIN_SIDE_M + 1e-9
    bottle = prepare_source(sources[0]).extents_m
    assert lo <= bottle.max() <= hi  # a slim bottle is not limited by the thinnest-side cap
    mug = prepare_source(sources[1]).extents_m
    assert mug.min() == pytest.approx(shapenet.CORE_MAX_MIN_SIDE_M) or lo <= mug.max()
    assert bottle[2] == pytest.approx(bottle.max())  # y up became z up
    # The sampled size depends on the id and the seed only.
    again = prepare_source(resolve_objects(f"shapenet:{tmp_path}")[0]).extents_m
    other = prepare_source(resolve_objects(f"shapenet:{tmp_path}?seed=5")[0]).extents_m
    assert np.allclose(again, bottle) and not np.allclose(other, bottle)


def test_shapenet_empty_folder_is_a_clear_error(tmp_path):
    with pytest.raises(ConfigError, match="neither ShapeNetSem"):
        resolve_objects(f"shapenet:{tmp_path}")
