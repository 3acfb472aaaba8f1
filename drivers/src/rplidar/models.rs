//! Model table: what the GET_INFO model byte means, which baud rate a model
//! talks at and how its motor is driven (docs/design.md §3.2, §3.5).

/// Device family, from the model byte's high nibble (`model >> 4`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Family {
    /// A-series (triangulation), major 1..=3.
    A,
    /// C-series, major 4.
    C,
    /// S-series (DTOF), major 6..=8.
    S,
    /// T-series (Ethernet), major 9..=11.
    T,
    /// M-series, major >= 12.
    M,
    /// Major 0 or 5: not a known family.
    Unknown,
}

/// How the host spins the motor.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MotorControl {
    /// A1: the USB adapter's DTR line, inverted (cleared = spinning).
    Dtr,
    /// A2/A3/C1 through the Slamtec adapter board: `SET_MOTOR_PWM` (0..=1023).
    Pwm,
    /// S/T/M-series: `HQ_MOTOR_SPEED_CTRL` in rpm.
    Rpm,
}

/// What the project knows about one model.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ModelSpec {
    /// Family of the model.
    pub family: Family,
    /// Major number (`model >> 4`).
    pub major: u8,
    /// Sub-model (`model & 0xF`).
    pub minor: u8,
    /// The baud rate the model's UART runs at by default.
    pub baud: u32,
    /// How its motor is driven.
    pub motor: MotorControl,
}

impl ModelSpec {
    /// Looks a model byte up. The SDK's own guess of the native rate from the
    /// hardware version is wrong for A1 HW 7 (docs/design.md §3.2), so the table
    /// keys on the model only.
    pub fn from_model_byte(model: u8) -> Self {
        let major = model >> 4;
        let minor = model & 0x0F;
        let family = match major {
            1..=3 => Family::A,
            4 => Family::C,
            6..=8 => Family::S,
            9..=11 => Family::T,
            12.. => Family::M,
            _ => Family::Unknown,
        };
        let baud = match (major, minor) {
            (1, _) => 115_200,
            // A2M7 and A2M12 run at 256000, the older A2s at 115200.
            (2, 7) | (2, 12) => 256_000,
            (2, _) => 115_200,
            (3, _) => 256_000,
            (4, _) => 460_800,
            (6, _) => 256_000,
            (7, _) | (8, _) => 1_000_000,
            _ => 256_000,
        };
        let motor = match family {
            Family::A if major == 1 => MotorControl::Dtr,
            Family::A | Family::C | Family::Unknown => MotorControl::Pwm,
            Family::S | Family::T | Family::M => MotorControl::Rpm,
        };
        Self {
            family,
            major,
            minor,
            baud,
            motor,
        }
    }

    /// The name the SDK prints ("A3M1", "C1M1", "S2M1"), or "model 0xNN".
    pub fn name(&self) -> String {
        match self.family {
            Family::A => format!("A{}M{}", self.major, self.minor),
            Family::C => format!("C{}M{}", self.major - 3, self.minor),
            Family::S => format!("S{}M{}", self.major - 5, self.minor),
            Family::T => format!("T{}M{}", self.major - 8, self.minor),
            Family::M => format!("M{}M{}", self.major - 11, self.minor),
            Family::Unknown => format!("model 0x{:02X}", (self.major << 4) | self.minor),
        }
    }

    /// Triangulation devices (A-series) versus time of flight (the rest).
    pub fn is_triangulation(&self) -> bool {
        self.major < 4
    }
}

/// Baud rates to try, in order, when GET_INFO gets no answer at the configured
/// rate (docs/design.md §3.5).
pub const BAUD_FALLBACKS: [u32; 4] = [256_000, 115_200, 1_000_000, 460_800];

/// The A3, the robot's LiDAR: 256000 baud 8N1.
pub const A3_BAUD: u32 = 256_000;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn table() {
        let a3 = ModelSpec::from_model_byte(0x31);
        assert_eq!(a3.name(), "A3M1");
        assert_eq!(a3.baud, 256_000);
        assert_eq!(a3.motor, MotorControl::Pwm);
        let a1 = ModelSpec::from_model_byte(0x18);
        assert_eq!(a1.name(), "A1M8");
        assert_eq!(a1.baud, 115_200);
        assert_eq!(a1.motor, MotorControl::Dtr);
        assert_eq!(ModelSpec::from_model_byte(0x41).name(), "C1M1");
        assert_eq!(ModelSpec::from_model_byte(0x41).baud, 460_800);
        assert_eq!(ModelSpec::from_model_byte(0x71).name(), "S2M1");
        assert_eq!(ModelSpec::from_model_byte(0x71).baud, 1_000_000);
        assert_eq!(ModelSpec::from_model_byte(0x27).baud, 256_000);
        assert_eq!(ModelSpec::from_model_byte(0x28).baud, 115_200);
        assert!(ModelSpec::from_model_byte(0x31).is_triangulation());
        assert_eq!(ModelSpec::from_model_byte(0x05).name(), "model 0x05");
    }
}
