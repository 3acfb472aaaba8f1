//! The Slamtec RPLIDAR (A3 first; A1/A2/C/S second): the wire protocol with no
//! I/O ([`protocol`], [`decode`]), the model table ([`models`]), the serial
//! device session with recovery ([`session`]) and a device emulator on a
//! pseudo-terminal ([`emulator`]). Facts and test vectors come from
//! `shared/reference/rplidar-protocol.md` (cited below as "doc §N").

pub mod decode;
pub mod emulator;
pub mod models;
pub mod protocol;
pub mod scan;
pub mod session;
