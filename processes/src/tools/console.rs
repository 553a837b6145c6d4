//! Printing for the `float` command line: a closed standard output (`float plan | head -1`)
//! ends the printing, never the program, so the work and its files still complete.

use std::io::Write;

/// Writes one line to standard output; a write error (a closed pipe) is ignored.
pub fn line(args: std::fmt::Arguments<'_>) {
    let mut out = std::io::stdout().lock();
    let _ = out.write_fmt(args).and_then(|()| out.write_all(b"\n"));
}

/// `println!` for the command line: see [`line()`].
#[macro_export]
macro_rules! say {
    () => { $crate::tools::console::line(format_args!("")) };
    ($($t:tt)*) => { $crate::tools::console::line(format_args!($($t)*)) };
}
