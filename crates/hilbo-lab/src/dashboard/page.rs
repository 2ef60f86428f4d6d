//! The dashboard page: one HTML document with its script, its style and
//! uPlot inlined, so the live server and a static report are the same page.
//! The live page connects to `/api/events`; the static page carries its
//! state in a `<script>` element and draws it once.

use super::DashboardState;

const TEMPLATE: &str = include_str!("../../assets/dashboard.html");
const STYLE: &str = include_str!("../../assets/dashboard.css");
const SCRIPT: &str = include_str!("../../assets/dashboard.js");
const UPLOT_JS: &str = include_str!("../../assets/vendor/uPlot.iife.min.js");
const UPLOT_CSS: &str = include_str!("../../assets/vendor/uPlot.min.css");

fn assemble(boot: &str) -> String {
    TEMPLATE
        .replace("/*UPLOT_CSS*/", UPLOT_CSS)
        .replace("/*STYLE*/", STYLE)
        .replace("/*UPLOT_JS*/", UPLOT_JS)
        .replace("/*SCRIPT*/", SCRIPT)
        // Last, so nothing in the data is taken for a marker.
        .replace("/*BOOT*/", boot)
}

/// The page served by a running session. It carries the session's control
/// token (hex, so it needs no escaping): the same-origin policy keeps other
/// origins from reading it (see [`super::auth`]).
pub fn live_page(token: &str) -> String {
    let token: String = token.chars().filter(char::is_ascii_hexdigit).collect();
    assemble(&format!(
        "window.HILBO_STATIC = null; window.HILBO_TOKEN = \"{token}\";"
    ))
}

/// JSON made safe inside a `<script>` element (no `</script>`, no `<!--`).
fn script_safe_json(state: &DashboardState) -> String {
    serde_json::to_string(state)
        .unwrap_or_else(|_| "null".into())
        .replace('<', "\\u003c")
        .replace('>', "\\u003e")
        .replace('&', "\\u0026")
}

/// A self-contained page showing `state` (a finished session's report).
pub fn static_page(state: &DashboardState) -> String {
    assemble(&format!(
        "window.HILBO_STATIC = {};",
        script_safe_json(state)
    ))
}
