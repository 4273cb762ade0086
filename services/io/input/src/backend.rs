//! The one trait every input device implements, and the key-map text printed at start.

use crate::{Action, InputError};
use std::fmt::Write as _;

/// An input device that turns what the operator does into [`Action`]s.
///
/// Contract: [`poll`](InputBackend::poll) never blocks; it appends the actions that arrived since the last call,
/// in order, to `out` (it never clears `out`), and returns at once when nothing arrived. The caller polls at its
/// own rate (e.g. once per control tick of a non-real-time thread) and passes its monotonic time, which backends
/// that time something (the wireless remote's staleness) use.
pub trait InputBackend {
    /// A short name for logs and the key-map header, e.g. `keyboard` or `gamepad (xbox profile)`.
    fn name(&self) -> &str;

    /// The bindings, as (what the operator does, the action it gives) pairs, for printing at start.
    fn key_map(&self) -> Vec<(String, String)>;

    /// Appends the actions that arrived since the last call to `out`. `now_ns` is the caller's monotonic clock.
    fn poll(&mut self, now_ns: u64, out: &mut Vec<Action>) -> Result<(), InputError>;

    /// A line for the operator that arrived since the last call (a gamepad plugged in or out, with the key map of
    /// the profile picked for it), oldest first; `None` when there is none. Devices without news keep the default.
    fn take_notice(&mut self) -> Option<String> {
        None
    }
}

/// The key map of `backend` as text for a person: a header line with its name, then one aligned
/// `binding  →  action` line each, e.g.
///
/// ```text
/// keyboard:
///   p              passive
///   space          damp
/// ```
pub fn key_map_text(backend: &dyn InputBackend) -> String {
    let map = backend.key_map();
    let width = map.iter().map(|(k, _)| k.chars().count()).max().unwrap_or(0);
    let mut text = format!("{}:\n", backend.name());
    for (binding, action) in &map {
        // Writing to a String cannot fail.
        let _ = writeln!(text, "  {binding:<width$}  {action}");
    }
    text
}

#[cfg(test)]
mod tests {
    use super::*;

    struct Fake;
    impl InputBackend for Fake {
        fn name(&self) -> &str {
            "fake"
        }
        fn key_map(&self) -> Vec<(String, String)> {
            vec![("p".into(), "passive".into()), ("space".into(), "damp".into())]
        }
        fn poll(&mut self, _now_ns: u64, out: &mut Vec<Action>) -> Result<(), InputError> {
            out.push(Action::Damp);
            Ok(())
        }
    }

    #[test]
    fn key_map_text_aligns_the_actions() {
        assert_eq!(key_map_text(&Fake), "fake:\n  p      passive\n  space  damp\n");
    }
}
