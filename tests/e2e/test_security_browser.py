"""In Chromium: a page from another port cannot open the app's websocket; in
token mode the printed URL works (its cookie carries the token to the
websocket the viser page opens without the URL's query)."""

from __future__ import annotations

import http.server
import threading

import pytest
import viser
from conftest import Page, free_port  # this folder is on sys.path (no package)


@pytest.fixture
def hostile_page_server():
    """A page on another port of 127.0.0.1 that tries the app's websocket, as the issue's did."""
    html = {"body": b""}

    class Handler(http.server.BaseHTTPRequestHandler):
        def do_GET(self):
            self.send_response(200)
            self.send_header("Content-Type", "text/html")
            self.end_headers()
            self.wfile.write(html["body"])

        def log_message(self, *args):
            pass

    httpd = http.server.ThreadingHTTPServer(("127.0.0.1", free_port()), Handler)
    thread = threading.Thread(target=httpd.serve_forever, daemon=True)
    thread.start()
    yield httpd.server_address[1], html
    httpd.shutdown()
    httpd.server_close()


def test_a_page_from_another_port_cannot_open_the_apps_websocket(browser, app, hostile_page_server):
    port, html = hostile_page_server
    html["body"] = f"""<!doctype html><script>
      window.result = {{opened: false, messages: 0, closed: false}};
      const ws = new WebSocket('ws://127.0.0.1:{app.port}', ['viser-v{viser.__version__}']);
      ws.onopen = () => {{ window.result.opened = true; }};
      ws.onmessage = () => {{ window.result.messages += 1; }};
      ws.onclose = () => {{ window.result.closed = true; }};
    </script>""".encode()
    refused = app.guard.refused
    clients = set(app.server.get_clients())
    tab = browser.new_page()
    try:
        tab.goto(f"http://127.0.0.1:{port}/")
        tab.wait_for_function("window.result && window.result.closed", timeout=30_000)
        result = tab.evaluate("window.result")
    finally:
        tab.close()
    assert result == {"opened": False, "messages": 0, "closed": True}
    assert app.guard.refused > refused
    assert set(app.server.get_clients()) <= clients


def test_token_mode_the_printed_url_works_in_the_browser(browser, tmp_path):
    from app.application import App
    from continuum.scenarios import load_scenario

    a = App(load_scenario("zero-input"), port=free_port(), output_dir=tmp_path, seed=1, require_token=True)
    a.start()
    try:
        assert "?token=" in a.url
        p = Page(browser, a)  # opens a.url, waits for the canvas and for the server to see this browser
        assert p.client is not None
        p.wait_until(lambda: len(p.frames) > 5, 30, "the scene over the websocket")
        p.page.close()
        # the same page without the token is refused
        tab = browser.new_page()
        response = tab.goto(a.url.split("?")[0])
        assert response.status == 403
        tab.close()
    finally:
        a.stop()
