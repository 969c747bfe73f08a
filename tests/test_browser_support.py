"""The headless-browser fixture itself: a page loads, and its console errors are collected."""


def test_browser_page_collects_console_errors(browser_page):
    browser_page.set_content("<p id='x'>hello</p><script>console.error('boom')</script>")
    assert browser_page.inner_text("#x") == "hello"
    assert any("boom" in e for e in browser_page.console_errors)
