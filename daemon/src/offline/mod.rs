//! The offline runner (`layoutctl run`) and evaluator (`layoutctl eval`): the
//! same engine as the daemon, driven deterministically over a dataset folder
//! (the paper's layout, or the simulator's output), writing the offline output
//! contract (docs/design.md §9.1).

mod eval;
mod history;
mod outputs;
mod run;

pub use eval::{evaluate, EvalReport};
pub use outputs::{write_floorplan, write_floorplan_svg};
pub use run::{run_dataset, RunOptions, RunSummary};
