"""How a robot stack wires the node in: a namespace, a remapped ``~/query``, the params file
under that namespace (a child process, real rclpy); the launch file and the RViz config
cross-checked against the package (launch is not installable here: it is compiled, not run)."""

import ast

import yaml
from conftest import ROOT
from node_process import new_domain, start_node, stop_node

from pairgs_ros.ros.client import QueryClient


def test_remapped_query_in_a_namespace_with_the_params_file(toy_model, tmp_path):
    folder, _, cache, _ = toy_model
    with open(ROOT / "params" / "pairgs.yaml") as handle:
        params = yaml.safe_load(handle)
    params["/**/pairgs"]["ros__parameters"].update(scene_dir=str(folder), cache_dir=str(cache),
                                                   frame_id="from_yaml")
    params_file = tmp_path / "pairgs.yaml"
    params_file.write_text(yaml.safe_dump(params))
    domain = new_domain()
    client = QueryClient(namespace="/robot/pairgs", domain_id=domain, query_topic="/task/object_request")
    node = start_node(domain, "--params-file", str(params_file), "-r", "__ns:=/robot",
                      "-r", "/robot/pairgs/query:=/task/object_request")
    try:
        client.wait_ready(120)
        assert client.publisher.get_subscription_count() == 1  # the helper node took the remap
        assert client.node.count_subscribers("/robot/pairgs/query") == 0
        last, points, _ = client.ask({"text": "red ball", "id": "remapped"})
        assert last["id"] == "remapped" and len(points) > 0
        assert client.target.header.frame_id == "from_yaml"  # the params file applied under /robot
    finally:
        client.close()
        output = stop_node(node)
    assert "Traceback" not in output, output


def _installed_files(monkeypatch):
    """setup.py's data_files, as colcon and pip install them: {share folder: [files]}."""
    import setuptools  # noqa: F401 (provides distutils)
    from distutils.core import run_setup

    monkeypatch.chdir(ROOT)  # setup.py globs relative to the package root
    return {folder: files for folder, files in run_setup("setup.py", stop_after="init").data_files}


def _calls(tree):
    """{function name: keyword arguments as AST nodes} of every call in ``tree``."""
    return {getattr(node.func, "id", getattr(node.func, "attr", "")): {k.arg: k.value for k in node.keywords}
            for node in ast.walk(tree) if isinstance(node, ast.Call)}


def test_launch_file_starts_this_package_with_its_parameters(monkeypatch):
    from pairgs_ros.ros.parameters import parameter_specs

    source = (ROOT / "launch" / "pairgs.launch.py").read_text()
    tree = ast.parse(compile(source, "pairgs.launch.py", "exec", ast.PyCF_ONLY_AST))
    calls = _calls(tree)
    node = calls["LifecycleNode"]
    assert (ast.literal_eval(node["package"]), ast.literal_eval(node["executable"]),
            ast.literal_eval(node["name"])) == ("pairgs_ros", "pairgs_node", "pairgs")
    setup = (ROOT / "setup.py").read_text()
    assert "pairgs_node = pairgs_ros.ros.node:console_main" in setup
    (overrides,) = [item for item in node["parameters"].elts if isinstance(item, ast.Dict)]
    assert {ast.literal_eval(key) for key in overrides.keys} <= set(parameter_specs()) | {"use_sim_time"}
    arguments = {ast.literal_eval(call.args[0]) for call in ast.walk(tree) if isinstance(call, ast.Call)
                 and getattr(call.func, "id", "") == "DeclareLaunchArgument"}
    used = {ast.literal_eval(call.args[0]) for call in ast.walk(tree) if isinstance(call, ast.Call)
            and getattr(call.func, "id", "") == "LaunchConfiguration"}
    assert used == arguments  # every argument declared is used, and none used undeclared
    installed = _installed_files(monkeypatch)
    for folder, name in (("params", "pairgs.yaml"), ("rviz", "pairgs.rviz")):
        assert f'"{folder}", "{name}"' in source and f"{folder}/{name}" in installed[f"share/pairgs_ros/{folder}"]
    assert installed["share/pairgs_ros/launch"] == ["launch/pairgs.launch.py"]


def test_rviz_config_shows_the_outputs_in_the_default_frame():
    from pairgs_ros.ros.outputs import OUTPUTS
    from pairgs_ros.ros.parameters import NODE_PARAMETERS

    with open(ROOT / "rviz" / "pairgs.rviz") as handle:
        config = yaml.safe_load(handle)
    manager = config["Visualization Manager"]
    assert manager["Global Options"]["Fixed Frame"] == NODE_PARAMETERS["frame_id"].default
    messages = {f"/pairgs/{output.topic}": output.message.__name__ for output in OUTPUTS}
    shown = [display for display in manager["Displays"] if "Topic" in display]
    assert {display["Topic"]["Value"] for display in shown} >= {"/pairgs/target", "/pairgs/markers"}
    for display in shown:  # an existing output, with a display of its type, latched as it is published
        assert display["Class"] == f"rviz_default_plugins/{messages[display['Topic']['Value']]}".replace(
            "PoseStamped", "Pose")
        assert display["Topic"]["Durability Policy"] == "Transient Local"
