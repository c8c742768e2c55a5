//! What every target asserts besides "no panic, no hang, no OOM": an error is one line that
//! starts with the file it is about (docs/ARCHITECTURE.md §11), so the command line prints it as
//! `error: <file>: <field>: <message>`.

/// The file name the targets pass to the parsers; every error must start with it.
pub const PATH: &str = "fuzz.input";

/// Panics (a libFuzzer crash) when `result` is an error that is not one line naming [`PATH`].
pub fn check<T>(result: &certipose::Result<T>) {
    if let Err(e) = result {
        let message = e.to_string();
        assert!(
            !message.contains(['\n', '\r']),
            "error is not one line: {message:?}"
        );
        assert!(
            message.starts_with(PATH),
            "error does not start with the file name: {message:?}"
        );
    }
}
