"""A screenshot of the Rerun viewer on a recording, without a display: a headless viewer
(Mesa's software Vulkan, lavapipe, is enough), the recording streamed into it, and the
viewer's own screenshot once it has loaded. How the README's picture is taken.

Usage: python view/screenshot.py FILE.rrd OUT.png [SECONDS to load, default 25]
(a Python with rerun-sdk==0.36.3, e.g. target/py-rerun/bin/python)
"""

import os
import socket
import subprocess
import sys
import time

import rerun_cli
from rerun.experimental import ViewerClient


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def main() -> None:
    rrd, png = os.path.abspath(sys.argv[1]), os.path.abspath(sys.argv[2])
    wait = float(sys.argv[3]) if len(sys.argv) > 3 else 25.0
    exe = os.path.join(os.path.dirname(rerun_cli.__file__), "rerun")
    port = free_port()
    viewer = ViewerClient.spawn(
        headless=True, port=port, hide_welcome_screen=True, executable_path=exe
    )
    try:
        time.sleep(3)
        # `rerun --port P FILE` streams FILE to the viewer already listening at P.
        subprocess.run([exe, "--port", str(port), rrd], check=True)
        time.sleep(wait)
        viewer.save_screenshot(png)
        time.sleep(2)
    finally:
        viewer.close()
    print(png)


if __name__ == "__main__":
    main()
