//! Where each of the 192 ToF zones points, so that normalised returns can be
//! drawn as 3D points. The caller (who knows the robot) passes the real table,
//! e.g. built from `lpnav-nav`'s mounts; [`RayTable::builtin`] is a simple
//! stand-in with the same defaults (three 8x8 groups, 45 deg field of view,
//! 4 m range, chest-mounted front/left/right) for tools run without one.
use crate::error::TelemetryError;
use lpnav_proto::messages::{RAY_GROUPS, RAY_ZONES};

pub const RAY_COUNT: usize = RAY_GROUPS * RAY_ZONES;

/// Origins and unit directions of all rays in the base frame (x forward,
/// y left, z up), in `Telemetry::rays` order, plus the range that a
/// normalised reading of 1 stands for.
#[derive(Debug, Clone, PartialEq)]
pub struct RayTable {
    origins: Vec<[f32; 3]>,
    directions: Vec<[f32; 3]>,
    range_m: f32,
}

impl RayTable {
    /// Checks sizes (192 each), finiteness, unit directions and a positive range.
    pub fn new(origins: Vec<[f32; 3]>, directions: Vec<[f32; 3]>, range_m: f32) -> Result<Self, TelemetryError> {
        let bad = |reason: String| TelemetryError::RayTable { reason };
        if origins.len() != RAY_COUNT || directions.len() != RAY_COUNT {
            return Err(bad(format!(
                "needs {RAY_COUNT} origins and directions, got {} and {}",
                origins.len(),
                directions.len()
            )));
        }
        if !(range_m.is_finite() && range_m > 0.0) {
            return Err(bad(format!("range {range_m} m is not positive")));
        }
        for (i, (o, d)) in origins.iter().zip(&directions).enumerate() {
            if o.iter().chain(d).any(|v| !v.is_finite()) {
                return Err(bad(format!("ray {i} has a non-finite component")));
            }
            let norm = d.iter().map(|v| v * v).sum::<f32>().sqrt();
            if (norm - 1.0).abs() > 1e-3 {
                return Err(bad(format!("direction {i} has length {norm}, expected a unit vector")));
            }
        }
        Ok(Self { origins, directions, range_m })
    }

    /// Three 8x8 groups with a 45 deg square field of view and 4 m range:
    /// front at (0.10, 0, 0.20) m looking ahead, left at (0.10, 0.10, 0.20)
    /// looking left (yaw +90 deg), right mirrored; row 0 at the top,
    /// column 0 leftmost seen from behind the sensor.
    pub fn builtin() -> Self {
        let fov = 45f32.to_radians();
        let mounts: [([f32; 3], f32); RAY_GROUPS] =
            [([0.10, 0.0, 0.20], 0.0), ([0.10, 0.10, 0.20], 90f32.to_radians()), ([0.10, -0.10, 0.20], (-90f32).to_radians())];
        let mut origins = Vec::with_capacity(RAY_COUNT);
        let mut directions = Vec::with_capacity(RAY_COUNT);
        for (pos, yaw) in mounts {
            let (s, c) = yaw.sin_cos();
            for row in 0..8 {
                let tz = ((0.5 - (row as f32 + 0.5) / 8.0) * fov).tan();
                for col in 0..8 {
                    let ty = ((0.5 - (col as f32 + 0.5) / 8.0) * fov).tan();
                    let n = (1.0 + ty * ty + tz * tz).sqrt();
                    let (x, y, z) = (1.0 / n, ty / n, tz / n);
                    directions.push([c * x - s * y, s * x + c * y, z]);
                    origins.push(pos);
                }
            }
        }
        Self { origins, directions, range_m: 4.0 }
    }

    /// Ray origins, base frame, m, in `Telemetry::rays` order.
    pub fn origins(&self) -> &[[f32; 3]] {
        &self.origins
    }

    /// Unit ray directions, base frame, in `Telemetry::rays` order.
    pub fn directions(&self) -> &[[f32; 3]] {
        &self.directions
    }

    pub fn range_m(&self) -> f32 {
        self.range_m
    }

    /// Base-frame points of the rays that returned (normalised reading < 1);
    /// readings of 1 (no return) are left out. Extra or missing readings
    /// beyond the table are ignored.
    pub fn points(&self, normalised: &[f32]) -> Vec<[f32; 3]> {
        normalised
            .iter()
            .zip(self.origins.iter().zip(&self.directions))
            .filter(|(rho, _)| rho.is_finite() && **rho < 0.999)
            .map(|(rho, (o, d))| {
                let dist = rho.clamp(0.0, 1.0) * self.range_m;
                [o[0] + d[0] * dist, o[1] + d[1] * dist, o[2] + d[2] * dist]
            })
            .collect()
    }
}

impl Default for RayTable {
    fn default() -> Self {
        Self::builtin()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn builtin_table_is_valid_and_front_centre_points_ahead() {
        let t = RayTable::builtin();
        let again = RayTable::new(t.origins.clone(), t.directions.clone(), t.range_m).unwrap();
        assert_eq!(again, t);
        let mut rays = vec![1.0; RAY_COUNT];
        rays[3 * 8 + 3] = 0.5; // front group, near the centre
        rays[64 + 3 * 8 + 3] = 0.25; // left group
        let pts = t.points(&rays);
        assert_eq!(pts.len(), 2);
        assert!(pts[0][0] > 1.9 && pts[0][1].abs() < 0.2, "front point {:?}", pts[0]);
        assert!(pts[1][1] > 0.9 && pts[1][0].abs() < 0.2, "left point {:?}", pts[1]);
    }

    #[test]
    fn bad_tables_are_refused() {
        let t = RayTable::builtin();
        assert!(RayTable::new(t.origins[..10].to_vec(), t.directions.clone(), 4.0).is_err());
        let mut dirs = t.directions.clone();
        dirs[5] = [2.0, 0.0, 0.0];
        assert!(RayTable::new(t.origins.clone(), dirs, 4.0).is_err());
        assert!(RayTable::new(t.origins.clone(), t.directions.clone(), 0.0).is_err());
    }
}
