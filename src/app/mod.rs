//! The command line's building blocks (feature `cli`): labelled image sets, evaluation, the
//! benchmark, the demo, plots and CSV helpers. A host linking vctx does not need them; they
//! are public so the `vctx` binary, the tests and the benchmarks share one implementation.

pub mod bench;
pub mod dataset;
pub mod demo;
pub mod eval;
pub mod io;
pub mod plot;
#[cfg(feature = "gpu")]
pub mod verify;
pub mod walks;
