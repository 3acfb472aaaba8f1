//! The Slamtec RPLIDAR (A3 first; A1/A2/C/S second): the wire protocol with no
//! I/O ([`protocol`], [`decode`], [`revolution`]), the model table
//! ([`models`]), the device's timing ([`timestamp`]) and the serial device
//! session with recovery ([`session`]). The device emulator the tests run
//! against is the `layoutd-rplidar-emulator` crate. The protocol facts it
//! relies on are summarised in docs/design.md §3 (cited below by section).

pub mod decode;
pub mod models;
pub mod protocol;
pub mod revolution;
pub mod scan;
pub mod session;
pub mod timestamp;
