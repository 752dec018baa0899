"""The viewer in a real browser: headless Chromium (Debian's chromium and chromium-driver)
driven by Selenium loads the page of `derma serve`, waits for three passes, moves the melanin
slider and checks that the image the page shows darkens, clicks a pixel and checks that its
81-bin spectrum is drawn, and saves a screenshot.

    python tests/browser/test_viewer.py DERMA_BIN [--scene SCENE.toml] [--screenshot PNG]
"""
import argparse
import os
import re
import subprocess
import sys
import tempfile
import time

from selenium import webdriver
from selenium.webdriver.chrome.service import Service
from selenium.webdriver.common.action_chains import ActionChains
from selenium.webdriver.common.by import By

SCENE = """
[model]
site = "forearm"
size_mm = 2.0
depth_mm = 1.0
mesh_resolution_mm = 0.04
[light]
type = "point"
position_mm = [0.0, 0.0, 10.0]
[camera]
position_mm = [0.0, -2.0, 6.0]
vfov_deg = 25.0
width = 64
height = 48
[render]
method = "ppm"
phase = "delta_eddington"
[ppm]
passes = 400
photons_per_pass = 4000
initial_nearest = 30
step_mm = 0.04
store_probability = 0.2
"""

# Mean of the sRGB values of the image element as the page shows it.
MEAN_BRIGHTNESS = """
const img = document.getElementById('image');
if (!img.complete || !img.naturalWidth) return null;
const c = document.createElement('canvas');
c.width = img.naturalWidth; c.height = img.naturalHeight;
const ctx = c.getContext('2d'); ctx.drawImage(img, 0, 0);
const d = ctx.getImageData(0, 0, c.width, c.height).data;
let s = 0; for (let i = 0; i < d.length; i += 4) s += d[i] + d[i + 1] + d[i + 2];
return s / (d.length / 4 * 3);
"""


def wait(what, cond, timeout=180):
    t0 = time.time()
    while time.time() - t0 < timeout:
        v = cond()
        if v:
            return v
        time.sleep(0.2)
    raise AssertionError(f"timed out waiting for {what}")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("derma")
    ap.add_argument("--scene")
    ap.add_argument("--screenshot", default="target/viewer-screenshot.png")
    ap.add_argument("--passes", type=int, default=3)
    ap.add_argument("--readme", action="store_true",
                    help="only wait for the passes, drag a box and take the screenshot")
    a = ap.parse_args()
    tmp = tempfile.mkdtemp()
    scene = a.scene
    if scene is None:
        scene = os.path.join(tmp, "scene.toml")
        with open(scene, "w") as f:
            f.write(SCENE)
    server = subprocess.Popen([a.derma, "serve", scene, "--port", "0"], stdout=subprocess.PIPE,
                              text=True)
    try:
        url = re.search(r"http://\S+/", server.stdout.readline()).group(0)
        opts = webdriver.ChromeOptions()
        opts.binary_location = "/usr/bin/chromium"
        for flag in ["--headless=new", "--no-sandbox", "--disable-gpu", "--disable-quic",
                     "--no-first-run", "--disable-background-networking",
                     "--disable-component-update", "--disable-sync",
                     "--window-size=1400,900", f"--user-data-dir={tmp}/profile"]:
            opts.add_argument(flag)
        driver = webdriver.Chrome(service=Service("/usr/bin/chromedriver"), options=opts)
        try:
            run(driver, url, a)
        finally:
            driver.quit()
    finally:
        server.terminate()
        server.wait(timeout=30)
    print("browser test passed; screenshot in", a.screenshot)


def passes_shown(driver, generation, n):
    body = driver.find_element(By.TAG_NAME, "body")
    shown = body.get_attribute("data-shown")
    passes = int(body.get_attribute("data-pass") or 0)
    return shown == str(generation) and passes >= n


def new_pick(driver, picked):
    """The pick panel's pixel once it shows a pixel not in `picked` with its 81-bin spectrum
    (the panel is redrawn after every pass, so it is read in one script call)."""
    where = driver.execute_script(
        "const w = document.getElementById('pick-where');"
        "return document.body.dataset.spectrum === '81' && w ? w.textContent : null;")
    return where if where and where not in picked else None


def run(driver, url, a):
    driver.get(url)
    wait("three passes", lambda: passes_shown(driver, 1, a.passes))
    before = wait("the image", lambda: driver.execute_script(MEAN_BRIGHTNESS))
    status = driver.find_element(By.ID, "status").text
    assert status in ("rendering", "done"), status
    if a.readme:
        overlay = driver.find_element(By.ID, "overlay")
        ActionChains(driver).move_to_element_with_offset(overlay, -60, -20).click_and_hold() \
            .move_by_offset(120, 60).release().perform()
        wait("the region's spectrum", lambda: driver.find_element(By.TAG_NAME, "body")
             .get_attribute("data-spectrum") == "81")
        time.sleep(1)
        driver.save_screenshot(a.screenshot)
        return

    # Move the melanin slider as a user does (arrow keys on the focused range input).
    slider = driver.find_element(By.ID, "melanin")
    start = float(slider.get_attribute("value"))
    slider.click()
    driver.execute_script(
        "const s = arguments[0]; s.value = arguments[1];"
        "s.dispatchEvent(new Event('input')); s.dispatchEvent(new Event('change'));",
        slider, "0.12")
    assert float(slider.get_attribute("value")) == 0.12 != start
    wait("three passes of the darker skin", lambda: passes_shown(driver, 2, a.passes))
    time.sleep(0.5)
    after = wait("the new image", lambda: driver.execute_script(MEAN_BRIGHTNESS))
    assert after < 0.9 * before, f"melanin 0.12: mean sRGB {after:.1f}, before {before:.1f}"
    assert driver.find_element(By.ID, "error").text == ""

    # Click pixels: the spectrum and the colour of each appear. Several clicks, so some land
    # while the next pass's image is loading (the element's natural size then reads 0).
    overlay = driver.find_element(By.ID, "overlay")
    picked = set()
    for dx, dy in [(x, y) for x in (-120, -60, 10, 70, 120) for y in (-50, 5, 50)]:
        ActionChains(driver).move_to_element_with_offset(overlay, dx, dy).click().perform()
        where = wait(f"the spectrum of the click at {dx}, {dy}",
                     lambda: new_pick(driver, picked), timeout=20)
        assert where.startswith("pixel ("), where
        picked.add(where)
    info = driver.execute_script("return document.getElementById('pixel-info').textContent")
    assert "L*a*b*" in info, info

    # A value above the viewer's ceilings is refused in the page, and the render goes on.
    width = driver.find_element(By.ID, "width")
    keep = width.get_attribute("value")
    driver.execute_script(
        "const s = arguments[0]; s.value = arguments[1]; s.dispatchEvent(new Event('change'));",
        width, "5000")
    wait("the error line", lambda: "ceiling" in driver.find_element(By.ID, "error").text)
    driver.execute_script(
        "const s = arguments[0]; s.value = arguments[1]; s.dispatchEvent(new Event('change'));",
        width, keep)
    wait("the error line to clear", lambda: driver.find_element(By.ID, "error").text == "")
    wait("a pass of the restored settings", lambda: passes_shown(driver, 3, 1))
    os.makedirs(os.path.dirname(os.path.abspath(a.screenshot)), exist_ok=True)
    driver.save_screenshot(a.screenshot)


if __name__ == "__main__":
    sys.exit(main())
