//! The offline runner (`layoutctl run`) and evaluator (`layoutctl eval`): the
//! same engine as the daemon, driven deterministically over a dataset folder
//! (the paper's layout, or the simulator's output), writing the offline output
//! contract (docs/design.md §9.1).

pub mod calibration_check;
mod eval;
mod history;
mod outputs;
mod recording;
mod run;

pub use eval::{evaluate, EvalReport};
pub use outputs::{write_floorplan, write_floorplan_svg};
pub use recording::{
    gray, is_recording, keyframe_row, recording_info, run_recording, Gray, RecordingInfo,
    RecordingRunOptions, RecordingSummary, KEYFRAMES_CSV_HEADER,
};
pub use run::{run_dataset, RunOptions, RunSummary};
