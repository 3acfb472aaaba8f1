//! The map service's request and response (`ROOT/map`): commands that need
//! arguments (`layoutctl map save | export | clear | info`, `layoutctl
//! localize --pose`), on a request-response service of their own beside the
//! control service, whose types stay as they are. Laid out like every
//! message (no implicit padding, versioned type names).

use iceoryx2::prelude::ZeroCopySend;

use crate::messages::SCHEMA_VERSION;

/// Bytes of the output directory in a [`MapRequest`].
pub const MAP_PATH_LEN: usize = 256;
/// Bytes of text in a [`MapResponse`].
pub const MAP_MESSAGE_LEN: usize = 256;

/// Commands of the map service.
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MapCommand {
    /// Reply with the map's summary.
    Info = 0,
    /// Save the state file (alignment and map) now.
    Save = 1,
    /// Write the map into `path` in `format` ([`MapExportFormat`]).
    Export = 2,
    /// Forget the restored map: the session's own map is the map.
    Clear = 3,
    /// Localise near `pose` (x, y, theta in the map's published frame).
    Localize = 4,
}

impl MapCommand {
    /// Decodes a request code.
    pub fn from_code(code: u32) -> Option<Self> {
        match code {
            0 => Some(Self::Info),
            1 => Some(Self::Save),
            2 => Some(Self::Export),
            3 => Some(Self::Clear),
            4 => Some(Self::Localize),
            _ => None,
        }
    }
}

/// Export formats of [`MapCommand::Export`].
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MapExportFormat {
    /// Nav2 map_server: `map.pgm` + `map.yaml`.
    Nav2 = 0,
    /// `floorplan.json`.
    Floorplan = 1,
    /// `floorplan.svg`.
    Svg = 2,
}

impl MapExportFormat {
    /// Decodes a format code.
    pub fn from_code(code: u32) -> Option<Self> {
        match code {
            0 => Some(Self::Nav2),
            1 => Some(Self::Floorplan),
            2 => Some(Self::Svg),
            _ => None,
        }
    }
}

/// A map request.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("layoutd.v2.MapRequest")]
pub struct MapRequest {
    /// [`SCHEMA_VERSION`] of the writer.
    pub schema_version: u32,
    /// [`MapCommand`] code.
    pub command: u32,
    /// Client-chosen id echoed in the response.
    pub request_id: u64,
    /// [`MapCommand::Localize`]: x (m), y (m), theta (rad).
    pub pose: [f64; 3],
    /// [`MapCommand::Export`]: a [`MapExportFormat`] code.
    pub format: u32,
    /// Valid bytes of `path`.
    pub path_len: u32,
    /// [`MapCommand::Export`]: the output directory, UTF-8, absolute.
    pub path: [u8; MAP_PATH_LEN],
}

impl MapRequest {
    /// A request; `None` when `path` does not fit.
    pub fn new(
        command: MapCommand,
        request_id: u64,
        pose: [f64; 3],
        format: MapExportFormat,
        path: &str,
    ) -> Option<Self> {
        if path.len() > MAP_PATH_LEN {
            return None;
        }
        let mut buf = [0u8; MAP_PATH_LEN];
        buf[..path.len()].copy_from_slice(path.as_bytes());
        Some(Self {
            schema_version: SCHEMA_VERSION,
            command: command as u32,
            request_id,
            pose,
            format: format as u32,
            path_len: path.len() as u32,
            path: buf,
        })
    }

    /// The path (`None` when not UTF-8).
    pub fn path(&self) -> Option<&str> {
        let n = (self.path_len as usize).min(MAP_PATH_LEN);
        std::str::from_utf8(&self.path[..n]).ok()
    }
}

/// A map response: a `CONTROL_*` result code, the frame and map now, and a
/// text message.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("layoutd.v2.MapResponse")]
pub struct MapResponse {
    /// [`SCHEMA_VERSION`] of the writer.
    pub schema_version: u32,
    /// `CONTROL_*` result code.
    pub result: u32,
    /// The request's id.
    pub request_id: u64,
    /// The published frame's map id.
    pub map_id: u64,
    /// The published frame's [`crate::LocalizationState`] code.
    pub localization: u32,
    /// Walls of the map that would be saved.
    pub map_walls: u32,
    /// Id of the map that would be saved (0: none yet).
    pub saved_map_id: u64,
    /// Keyframe poses in it.
    pub map_keyframes: u64,
    /// Valid bytes of `message`.
    pub message_len: u32,
    /// Reserved, zero.
    pub _reserved: u32,
    /// UTF-8 text (not NUL-terminated).
    pub message: [u8; MAP_MESSAGE_LEN],
}

impl MapResponse {
    /// A response with a message, cut at a character boundary to fit; the
    /// counts zero.
    pub fn new(request_id: u64, result: u32, message: &str) -> Self {
        let mut buf = [0u8; MAP_MESSAGE_LEN];
        let mut n = message.len().min(MAP_MESSAGE_LEN);
        while !message.is_char_boundary(n) {
            n -= 1;
        }
        buf[..n].copy_from_slice(&message.as_bytes()[..n]);
        Self {
            schema_version: SCHEMA_VERSION,
            result,
            request_id,
            map_id: 0,
            localization: 0,
            map_walls: 0,
            saved_map_id: 0,
            map_keyframes: 0,
            message_len: n as u32,
            _reserved: 0,
            message: buf,
        }
    }

    /// The message text (lossy on invalid UTF-8 from a foreign peer).
    pub fn message(&self) -> String {
        let n = (self.message_len as usize).min(MAP_MESSAGE_LEN);
        String::from_utf8_lossy(&self.message[..n]).into_owned()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn no_implicit_padding_and_round_trips() {
        assert_eq!(
            size_of::<MapRequest>(),
            4 + 4 + 8 + 24 + 4 + 4 + MAP_PATH_LEN
        );
        assert_eq!(
            size_of::<MapResponse>(),
            4 + 4 + 8 + 8 + 4 + 4 + 8 + 8 + 4 + 4 + MAP_MESSAGE_LEN
        );
        let r = MapRequest::new(
            MapCommand::Export,
            3,
            [0.0; 3],
            MapExportFormat::Nav2,
            "/tmp/out",
        )
        .expect("fits");
        assert_eq!(r.path(), Some("/tmp/out"));
        assert!(MapRequest::new(
            MapCommand::Export,
            3,
            [0.0; 3],
            MapExportFormat::Nav2,
            &"x".repeat(300)
        )
        .is_none());
        assert_eq!(
            MapResponse::new(1, 0, "é".repeat(200).as_str())
                .message()
                .len(),
            256
        );
        assert_eq!(MapCommand::from_code(4), Some(MapCommand::Localize));
        assert_eq!(MapExportFormat::from_code(3), None);
    }
}
