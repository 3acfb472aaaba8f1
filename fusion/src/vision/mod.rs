//! The vision front end (docs/design.md §5.2, §6.1; paper section II-B and
//! II-C-1): gray pyramids, corners spread towards the floor, pyramidal KLT with
//! a forward-backward check and an optional floor-homography prior, line
//! segments split into vertical and other, the vertical vanishing point
//! (RANSAC + least squares, accumulated over frames), and the top-down
//! rotation R_g and homography H_g of eq. 1.
//!
//! Images come in as raw 8-bit gray buffers ([`GrayView`]); there is no I/O.

pub mod corners;
pub mod floor_motion;
pub mod floor_normal;
pub mod frontend;
pub mod image;
pub mod klt;
pub mod lines;
pub mod pyramid;
pub mod topdown;
pub mod turn_axis;
pub mod vanishing;

pub use frontend::{Frame, FrontEnd, FrontEndError, FrontEndParams};
pub use image::{GrayImage, GrayView, ImageError};
