"""par4_description is the model and its maths: every module imports with ROS out of reach."""

import pkgutil
import subprocess
import sys
import textwrap

import par4_description

# Top-level names of the ROS Python side (client library, message packages, middleware glue).
ROS = ("rclpy", "rcl_interfaces", "rosidl_runtime_py", "rosidl_parser", "builtin_interfaces", "std_msgs",
       "sensor_msgs", "geometry_msgs", "tf2_msgs", "visualization_msgs", "rosgraph_msgs", "par4_interfaces",
       "ament_index_python", "par4_runtime")


def test_every_module_imports_without_ros():
    modules = sorted(m.name for m in pkgutil.walk_packages(par4_description.__path__, "par4_description."))
    assert "par4_description.geometry" in modules and "par4_description.params" in modules
    script = textwrap.dedent(f"""
        import importlib, sys

        BLOCKED = {ROS!r}

        class Block:
            def find_spec(self, name, path=None, target=None):
                if name.split(".")[0] in BLOCKED:
                    raise ImportError(f"{{name}} imported")
                return None

        before = set(sys.modules)  # a .pth file may have imported something already: compared below
        sys.meta_path.insert(0, Block())
        for name in {modules!r}:
            importlib.import_module(name)
        late = sorted(m for m in set(sys.modules) - before if m.split(".")[0] in BLOCKED)
        assert not late, late
        print("ok", len({modules!r}))
    """)
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and out.stdout.startswith("ok"), out.stderr[-2000:]


def test_the_blocker_catches_an_import():
    """The same check fails for a module that imports rclpy (the test can fail)."""
    script = textwrap.dedent(f"""
        import sys

        class Block:
            def find_spec(self, name, path=None, target=None):
                if name.split(".")[0] in {ROS!r}:
                    raise ImportError(name + " imported")
                return None

        sys.modules.pop("rclpy", None)
        sys.meta_path.insert(0, Block())
        import rclpy
    """)
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert out.returncode != 0 and "rclpy imported" in out.stderr
