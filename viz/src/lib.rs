//! layoutd-viz: a live view of layoutd in Foxglove or Lichtblick.
//!
//! A separate process that subscribes to layoutd's iceoryx2 services as the
//! recorder does ([`layoutd_record::live`]) and serves them over the
//! Foxglove WebSocket protocol, with the Foxglove SDK's server (`foxglove`
//! crate, feature `websocket`). That server negotiates the protocol under
//! the name `foxglove.sdk.v1` (the messages of `foxglove.websocket.v1`,
//! whose name it no longer accepts): the Foxglove app and the Lichtblick
//! releases that know the new name (added in December 2025) offer it; an
//! older client is refused at the handshake (HTTP 400). The
//! channels are the recorder's Foxglove channels, encoded by the same code
//! ([`layoutd_record::foxglove`]), plus the calibration check:
//!
//! | topic | schema |
//! |---|---|
//! | `/lidar/points` | `foxglove.PointCloud` (frame `lidar`) |
//! | `/tf` | `foxglove.FrameTransforms`: `map` -> `lidar`, `lidar` -> `camera` while the alignment is valid |
//! | `/camera/image/compressed` | `foxglove.CompressedImage` (JPEG) of the frames the daemon paired with its keyframes |
//! | `/camera/calibration` | `foxglove.CameraCalibration` (the config's intrinsics, scaled to the image) |
//! | `/layout/scene` | `foxglove.SceneUpdate`: walls, floor region, corners (frame `map`) |
//! | `/camera/labels` | `foxglove.RawImage`: the segmentation |
//! | `/alignment/status` | JSON (`layoutd.AlignmentStatus`) |
//! | `/calibration/check` | `foxglove.CompressedImage`: [`check`] |
//!
//! **It never slows layoutd.** It is one more iceoryx2 subscriber (a
//! publisher never waits for it; a slow subscriber loses its oldest
//! samples). Its receiver copies each sample out at once and hands it to a
//! worker over a bounded queue that drops when full (counted); the worker
//! encodes only what a connected client subscribed to (nothing at all while
//! no client is connected), and the server drops a slow client's oldest
//! messages (`[viz] client_backlog`).
//!
//! **Dependencies.** tokio and the websocket stack come in with this
//! crate's `foxglove/websocket` feature only. The daemon's build
//! (`cargo build -p layoutd`) does not have them: `cargo tree -p layoutd -e
//! normal -i tokio` finds nothing.
#![cfg_attr(not(test), deny(clippy::unwrap_used))]

pub mod check;
pub mod view;
