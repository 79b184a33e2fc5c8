"""Headless Chromium for the page tests (the BVH viewer, the experiment report): load a local
page, get its DOM after the load event, a screenshot and the page's console messages.

Console messages: Chromium (--enable-logging=stderr --v=0) logs every console message of a
web page at INFO, whatever its level, as
  [PID:TID:MMDD/HHMMSS.US:INFO:CONSOLE:LINE] "MESSAGE", source: URL (LINE)
(older releases: "INFO:CONSOLE(LINE)]"), so stderr cannot tell console.error from console.log.
liftkit's pages therefore write to the console only on an error: any message is a failure.
tests/motion/test_viewer.py proves with a fixture page that the detector sees both."""
import os
import re
import shutil
import signal
import subprocess

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
CONSOLE_LINE = re.compile(r'^\[[^\]\n]*:CONSOLE(?::\d+|\(\d+\))\] "(.*)$', re.M)


def console_messages(stderr):
    """The page's console messages in Chromium's stderr (any level; see the module docstring)."""
    return CONSOLE_LINE.findall(stderr)


def load_page(page, fragment, out_dir, tag, width, height, virtual_time_ms=None):
    """Loads file://PAGE#FRAGMENT at WIDTH x HEIGHT: returns (dom, screenshot path, stderr).

    The screenshot and --dump-dom come after the load event; pages that draw before it need
    no --virtual-time-budget. Under load, a run with virtual time now and then never finishes
    (seen about 1 in 16 runs, two at a time, without the --disable-* flags below): a run is
    killed after 45 s and tried once more."""
    shot = os.path.join(out_dir, tag + ".png")
    url = "file://" + page + ("#" + fragment if fragment else "")
    args = [CHROMIUM, "--headless=new", "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
            "--enable-logging=stderr", "--v=0", f"--window-size={width},{height}", "--hide-scrollbars",
            "--no-first-run", "--disable-extensions", "--disable-component-update", "--disable-background-networking",
            "--disable-sync", "--disable-default-apps", "--disable-breakpad", "--disable-crash-reporter",
            "--user-data-dir=" + os.path.join(out_dir, "profile-" + tag), "--screenshot=" + shot, "--dump-dom"]
    if virtual_time_ms:
        args.append(f"--virtual-time-budget={virtual_time_ms}")
    out_path, err_path = os.path.join(out_dir, tag + ".dom"), os.path.join(out_dir, tag + ".stderr")
    for _ in range(2):
        # Files, not pipes: Chromium's helper processes may hold a pipe open after it exits.
        with open(out_path, "w") as out, open(err_path, "w") as err:
            proc = subprocess.Popen(args + [url], stdout=out, stderr=err, start_new_session=True)
            try:
                proc.wait(timeout=45)
                break
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
    with open(out_path) as out, open(err_path) as err:
        return out.read(), shot, err.read()
