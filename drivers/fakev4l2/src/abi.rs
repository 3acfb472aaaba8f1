//! The V4L2 ABI the shim answers: the kernel's structs (as bindgen'ed by
//! `v4l2-sys-mit`, re-exported by `v4l`) and the ioctl request numbers,
//! computed here from the kernel's `_IOC` layout and the struct sizes, and
//! checked in tests against both the kernel's published values and the ones
//! the `v4l` crate sends.

use std::mem::size_of;
pub use v4l::v4l_sys as sys;

const IOC_WRITE: u32 = 1;
const IOC_READ: u32 = 2;

/// `_IOC(dir, 'V', nr, size)` of `<asm-generic/ioctl.h>`.
const fn ioc(dir: u32, nr: u32, size: usize) -> u32 {
    (dir << 30) | ((size as u32) << 16) | ((b'V' as u32) << 8) | nr
}
const fn iowr(nr: u32, size: usize) -> u32 {
    ioc(IOC_READ | IOC_WRITE, nr, size)
}

/// `VIDIOC_QUERYCAP`.
pub const VIDIOC_QUERYCAP: u32 = ioc(IOC_READ, 0, size_of::<sys::v4l2_capability>());
/// `VIDIOC_ENUM_FMT`.
pub const VIDIOC_ENUM_FMT: u32 = iowr(2, size_of::<sys::v4l2_fmtdesc>());
/// `VIDIOC_G_FMT`.
pub const VIDIOC_G_FMT: u32 = iowr(4, size_of::<sys::v4l2_format>());
/// `VIDIOC_S_FMT`.
pub const VIDIOC_S_FMT: u32 = iowr(5, size_of::<sys::v4l2_format>());
/// `VIDIOC_REQBUFS`.
pub const VIDIOC_REQBUFS: u32 = iowr(8, size_of::<sys::v4l2_requestbuffers>());
/// `VIDIOC_QUERYBUF`.
pub const VIDIOC_QUERYBUF: u32 = iowr(9, size_of::<sys::v4l2_buffer>());
/// `VIDIOC_QBUF`.
pub const VIDIOC_QBUF: u32 = iowr(15, size_of::<sys::v4l2_buffer>());
/// `VIDIOC_DQBUF`.
pub const VIDIOC_DQBUF: u32 = iowr(17, size_of::<sys::v4l2_buffer>());
/// `VIDIOC_STREAMON`.
pub const VIDIOC_STREAMON: u32 = ioc(IOC_WRITE, 18, size_of::<libc::c_int>());
/// `VIDIOC_STREAMOFF`.
pub const VIDIOC_STREAMOFF: u32 = ioc(IOC_WRITE, 19, size_of::<libc::c_int>());
/// `VIDIOC_G_PARM`.
pub const VIDIOC_G_PARM: u32 = iowr(21, size_of::<sys::v4l2_streamparm>());
/// `VIDIOC_S_PARM`.
pub const VIDIOC_S_PARM: u32 = iowr(22, size_of::<sys::v4l2_streamparm>());
/// `VIDIOC_TRY_FMT`.
pub const VIDIOC_TRY_FMT: u32 = iowr(64, size_of::<sys::v4l2_format>());
/// `VIDIOC_ENUM_FRAMESIZES`.
pub const VIDIOC_ENUM_FRAMESIZES: u32 = iowr(74, size_of::<sys::v4l2_frmsizeenum>());
/// `VIDIOC_ENUM_FRAMEINTERVALS`.
pub const VIDIOC_ENUM_FRAMEINTERVALS: u32 = iowr(75, size_of::<sys::v4l2_frmivalenum>());

/// The FourCC code of four ASCII bytes, as V4L2 stores it (little-endian).
pub const fn fourcc(code: &[u8; 4]) -> u32 {
    u32::from_le_bytes(*code)
}

/// `V4L2_PIX_FMT_GREY`.
pub const PIX_GREY: u32 = fourcc(b"GREY");
/// `V4L2_PIX_FMT_YUYV`.
pub const PIX_YUYV: u32 = fourcc(b"YUYV");
/// `V4L2_PIX_FMT_MJPEG`.
pub const PIX_MJPG: u32 = fourcc(b"MJPG");

/// The four characters of a FourCC, for messages.
pub fn fourcc_str(code: u32) -> String {
    code.to_le_bytes()
        .iter()
        .map(|&b| if b.is_ascii_graphic() { b as char } else { '?' })
        .collect()
}

#[cfg(all(test, target_arch = "x86_64"))]
mod tests {
    use super::*;
    use v4l::v4l2::vidioc;

    /// Values from the kernel's `videodev2.h` on x86_64 (e.g. `strace` output).
    #[test]
    fn ioctl_numbers_match_the_kernel() {
        assert_eq!(VIDIOC_QUERYCAP, 0x8068_5600);
        assert_eq!(VIDIOC_ENUM_FMT, 0xc040_5602);
        assert_eq!(VIDIOC_G_FMT, 0xc0d0_5604);
        assert_eq!(VIDIOC_S_FMT, 0xc0d0_5605);
        assert_eq!(VIDIOC_REQBUFS, 0xc014_5608);
        assert_eq!(VIDIOC_QUERYBUF, 0xc058_5609);
        assert_eq!(VIDIOC_QBUF, 0xc058_560f);
        assert_eq!(VIDIOC_DQBUF, 0xc058_5611);
        assert_eq!(VIDIOC_STREAMON, 0x4004_5612);
        assert_eq!(VIDIOC_STREAMOFF, 0x4004_5613);
        assert_eq!(VIDIOC_G_PARM, 0xc0cc_5615);
        assert_eq!(VIDIOC_S_PARM, 0xc0cc_5616);
        assert_eq!(VIDIOC_TRY_FMT, 0xc0d0_5640);
        assert_eq!(VIDIOC_ENUM_FRAMESIZES, 0xc02c_564a);
        assert_eq!(VIDIOC_ENUM_FRAMEINTERVALS, 0xc034_564b);
    }

    #[test]
    fn ioctl_numbers_match_what_v4l_sends() {
        for (ours, theirs) in [
            (VIDIOC_QUERYCAP, vidioc::VIDIOC_QUERYCAP),
            (VIDIOC_ENUM_FMT, vidioc::VIDIOC_ENUM_FMT),
            (VIDIOC_G_FMT, vidioc::VIDIOC_G_FMT),
            (VIDIOC_S_FMT, vidioc::VIDIOC_S_FMT),
            (VIDIOC_REQBUFS, vidioc::VIDIOC_REQBUFS),
            (VIDIOC_QUERYBUF, vidioc::VIDIOC_QUERYBUF),
            (VIDIOC_QBUF, vidioc::VIDIOC_QBUF),
            (VIDIOC_DQBUF, vidioc::VIDIOC_DQBUF),
            (VIDIOC_STREAMON, vidioc::VIDIOC_STREAMON),
            (VIDIOC_STREAMOFF, vidioc::VIDIOC_STREAMOFF),
            (VIDIOC_G_PARM, vidioc::VIDIOC_G_PARM),
            (VIDIOC_S_PARM, vidioc::VIDIOC_S_PARM),
            (VIDIOC_TRY_FMT, vidioc::VIDIOC_TRY_FMT),
            (VIDIOC_ENUM_FRAMESIZES, vidioc::VIDIOC_ENUM_FRAMESIZES),
            (
                VIDIOC_ENUM_FRAMEINTERVALS,
                vidioc::VIDIOC_ENUM_FRAMEINTERVALS,
            ),
        ] {
            assert_eq!(u64::from(ours), theirs);
        }
    }

    #[test]
    fn fourcc_strings() {
        assert_eq!(fourcc_str(PIX_MJPG), "MJPG");
        assert_eq!(PIX_GREY, 0x5945_5247);
    }
}
