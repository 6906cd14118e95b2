"""Render a recording in Rerun's headless viewer and save a screenshot (the README picture).

    smamuscle run sma-kalman --rrd sma-kalman.rrd
    python docs/screenshot.py sma-kalman.rrd docs/rerun-sma-kalman.png

Needs a software Vulkan driver on a machine without a GPU or screen
(Debian: ``apt-get install mesa-vulkan-drivers libvulkan1``).
"""
import os
import sys
import time

os.environ.setdefault("WGPU_BACKEND", "vulkan")

from rerun.experimental import ViewerClient  # noqa: E402

from smamuscle.viz.streams import rerun_executable  # noqa: E402

if __name__ == "__main__":
    rrd, png = (os.path.abspath(p) for p in sys.argv[1:3])
    viewer = ViewerClient.spawn(headless=True, port=19881, executable_path=rerun_executable(),
                                hide_welcome_screen=True)
    try:
        viewer.open(rrd)
        time.sleep(6)  # let the software rasterizer draw every view
        viewer.save_screenshot(png)
    finally:
        viewer.quit()
    print(f"wrote {png}")
