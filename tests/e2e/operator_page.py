#!/usr/bin/env python3
"""Drives vsetd's operator page in headless Chromium (tests/e2e/operator_page_test.cpp).

    operator_page.py CHROMIUM URL

Talks to Chromium over --remote-debugging-pipe (the DevTools protocol on fds 3 and 4, standard
library only): loads URL, reads the page's live numbers twice, then moves the render.keyer.gain
slider with the keyboard as an operator would (Home: below the daemon's range, refused; End: the
slider's top, accepted). Prints one JSON object with what the page showed; exits 1 on a timeout.
"""
import fcntl
import json
import os
import subprocess
import sys
import tempfile
import time


class Browser:
    def __init__(self, chromium):
        to_chrome_r, self.to_chrome = os.pipe()
        self.from_chrome, from_chrome_w = os.pipe()
        # Above 4 first: dup2 onto itself would keep a pipe's close-on-exec flag.
        for name in ("to_chrome_r", "from_chrome_w"):
            fd = locals()[name]
            high = fcntl.fcntl(fd, fcntl.F_DUPFD_CLOEXEC, 10)
            os.close(fd)
            if name == "to_chrome_r":
                to_chrome_r = high
            else:
                from_chrome_w = high
        # The child's fd 3 reads commands and fd 4 writes answers; dup2 in the child so the
        # numbers are right whatever the pipes got here (os.dup2 makes them inheritable).
        def fds():
            os.dup2(to_chrome_r, 3)
            os.dup2(from_chrome_w, 4)

        self.profile = tempfile.TemporaryDirectory(prefix="vset-chromium-")
        self.proc = subprocess.Popen(
            [chromium, "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
             "--no-default-browser-check", "--remote-debugging-pipe", "--window-size=1300,1000",
             "--user-data-dir=" + self.profile.name, "about:blank"],
            # close_fds would close 3 and 4 after preexec_fn; the pipes themselves are not
            # inheritable (PEP 446), so nothing else leaks.
            preexec_fn=fds, close_fds=False,
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        os.close(to_chrome_r)
        os.close(from_chrome_w)
        self.buffer = b""
        self.next_id = 0
        self.session = None

    def call(self, method, params=None, timeout=20.0):
        self.next_id += 1
        message = {"id": self.next_id, "method": method, "params": params or {}}
        if self.session:
            message["sessionId"] = self.session
        os.write(self.to_chrome, json.dumps(message).encode() + b"\0")
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            while b"\0" in self.buffer:
                raw, self.buffer = self.buffer.split(b"\0", 1)
                answer = json.loads(raw)
                if answer.get("id") == self.next_id:
                    if "error" in answer:
                        raise RuntimeError(method + ": " + json.dumps(answer["error"]))
                    return answer["result"]
            chunk = os.read(self.from_chrome, 1 << 16)
            if not chunk:
                raise RuntimeError("chromium closed the pipe")
            self.buffer += chunk
        raise TimeoutError(method)

    def open(self, url):
        target = self.call("Target.createTarget", {"url": "about:blank"})["targetId"]
        self.session = self.call("Target.attachToTarget", {"targetId": target, "flatten": True})["sessionId"]
        self.call("Page.enable")
        self.call("Emulation.setFocusEmulationEnabled", {"enabled": True})
        self.call("Page.navigate", {"url": url})

    def js(self, expression):
        r = self.call("Runtime.evaluate", {"expression": expression, "returnByValue": True, "awaitPromise": True})
        if "exceptionDetails" in r:
            raise RuntimeError(expression + ": " + json.dumps(r["exceptionDetails"]))
        return r["result"].get("value")

    def key(self, name, code):
        for kind in ("rawKeyDown", "keyUp"):
            self.call("Input.dispatchKeyEvent",
                      {"type": kind, "key": name, "code": name, "windowsVirtualKeyCode": code})

    def wait_for(self, expression, timeout=20.0):
        end = time.monotonic() + timeout
        last = None
        while time.monotonic() < end:
            try:
                v = self.js(expression)
                if v:
                    return v
            except RuntimeError as e:  # the page is still loading
                last = e
            time.sleep(0.1)
        raise TimeoutError(expression + (f" (last: {last})" if last else ""))

    def close(self):
        try:
            self.call("Browser.close", timeout=5.0)
        except Exception:
            pass
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self.profile.cleanup()


def main():
    chromium, url = sys.argv[1], sys.argv[2]
    b = Browser(chromium)
    out = {}
    try:
        b.open(url)
        fields = "Number(document.getElementById('fields').textContent)"
        out["fields_first"] = b.wait_for(f"{fields} > 0 && {fields}")
        out["pan_first"] = b.js("document.getElementById('cam-pan')?.textContent")
        time.sleep(1.5)
        out["fields_later"] = b.js(fields)
        out["pan_later"] = b.js("document.getElementById('cam-pan')?.textContent")
        out["composite_width"] = b.wait_for("document.getElementById('composite').naturalWidth")
        out["matte_stats"] = b.wait_for("document.getElementById('matte-stats').textContent")
        out["connection"] = b.js("document.getElementById('connection').textContent")
        slider = "document.querySelector('input[data-key=\"render.keyer.gain\"]')"
        out["slider_type"] = b.wait_for(f"{slider} && {slider}.type")
        out["slider_before"] = b.js(f"Number({slider}.value)")
        message = "document.getElementById('message').textContent"
        b.js(f"{slider}.focus()")
        b.key("Home", 36)  # the slider's bottom, 0: under the daemon's range
        out["refused_message"] = b.wait_for(f"{message}.includes('render.keyer.gain') && {message}")
        out["slider_after_refusal"] = b.wait_for(f"Number({slider}.value) === {out['slider_before']} && "
                                                 f"Number({slider}.value)")
        b.key("End", 35)  # the slider's top
        out["accepted_message"] = b.wait_for(f"{message}.includes('not saved') && {message}")
        out["slider_after"] = b.js(f"Number({slider}.value)")
    except Exception as e:  # noqa: BLE001 - reported to the test, which fails on it
        out["error"] = f"{type(e).__name__}: {e}"
    finally:
        b.close()
    print(json.dumps(out))
    return 1 if "error" in out else 0


if __name__ == "__main__":
    sys.exit(main())
