"""``pairgs query``, the demo and the node hand out the same target clouds: one answer path."""

import shutil

import numpy as np

from pairgs_ros.cli import main
from pairgs_ros.demo import DEMO_QUERIES, run_demo
from pairgs_ros.io.scene import read_ply


def _cli_target(scene, text, out):
    """The means ``pairgs query SCENE TEXT --out`` writes, (K, 3) float32 (K = 0 when nothing matched)."""
    assert main(["query", str(scene), text, "--out", str(out)]) == 0
    return read_ply(out).means.astype(np.float32)


def test_cli_demo_and_node_give_identical_target_clouds(toy_scene_dir, tmp_path, capsys):
    from node_process import client_and_node

    folder, _ = toy_scene_dir
    demo_out = tmp_path / "demo"
    scene = demo_out / "tabletop"  # the demo takes a scene already there as its tabletop
    shutil.copytree(folder, scene, ignore=shutil.ignore_patterns(".pairgs_cache"))
    assert run_demo(str(demo_out), timeout=300) == 0  # raises when the node's clouds differ from its files
    printed = capsys.readouterr().out
    assert all(text in printed for _, text in DEMO_QUERIES)

    with client_and_node("-p", f"scene_dir:={scene}") as (client, _):
        assert client.wait_ready(120)["cache_hit"] is True  # the model the demo built
        for number, (kind, text) in enumerate(DEMO_QUERIES):
            last, cloud, _ = client.ask(text, timeout=60)
            cli = _cli_target(scene, text, tmp_path / f"cli_{number}.ply")
            np.testing.assert_array_equal(cloud, cli, err_msg=f"node and pairgs query differ for {text!r}")
            demo_file = demo_out / f"target_{number}_{text.replace(' ', '_')}.ply"
            if kind == "absent":
                assert not last["match"] and len(cloud) == 0 and not demo_file.exists()
                continue
            assert len(cloud) > 0 and last["points"] == len(cloud)
            np.testing.assert_array_equal(read_ply(demo_file).means.astype(np.float32), cloud,
                                          err_msg=f"the demo's file and the node differ for {text!r}")
