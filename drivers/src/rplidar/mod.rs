//! The Slamtec RPLIDAR (A3 first; A1/A2/C/S second): the wire protocol with no
//! I/O ([`protocol`], [`decode`]), the model table ([`models`]), the serial
//! device session with recovery ([`session`]) and a device emulator on a
//! pseudo-terminal ([`emulator`]). The protocol facts it relies on are
//! summarised in docs/design.md §3 (cited below by section).

pub mod decode;
pub mod emulator;
pub mod models;
pub mod protocol;
pub mod scan;
pub mod session;
