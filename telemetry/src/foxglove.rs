//! Foxglove's standard messages, from Foxglove's own SDK (the `foxglove`
//! crate's [`foxglove::messages`], protobuf-encoded, each with the schema the
//! SDK ships), built from [`Telemetry`]: the base pose ([`pose_in_frame`]),
//! the world-to-base transform ([`frame_transform`]), the ray returns as a
//! point cloud in the base frame ([`point_cloud`]) and the goal and obstacles
//! as a scene ([`goal_scene`], [`obstacle_scene`]).
//!
//! The same messages go to MCAP files ([`crate::record`]) and to the
//! Foxglove app live ([`crate::live`]).
use crate::rays::RayTable;
use foxglove::messages::{
    packed_element_field::NumericType, Color, CubePrimitive, Duration, FrameTransform, PackedElementField, PointCloud,
    Pose, PoseInFrame, Quaternion, SceneEntity, SceneUpdate, SpherePrimitive, Timestamp, Vector3,
};
use foxglove::{Encode, Schema};
use lpnav_proto::layout::BoxObstacle;
use lpnav_proto::messages::Telemetry;

pub const POSE_IN_FRAME: &str = "foxglove.PoseInFrame";
pub const FRAME_TRANSFORM: &str = "foxglove.FrameTransform";
pub const POINT_CLOUD: &str = "foxglove.PointCloud";
pub const SCENE_UPDATE: &str = "foxglove.SceneUpdate";

/// Message encoding of every Foxglove channel (the SDK's schemas are protobuf).
pub const MESSAGE_ENCODING: &str = "protobuf";

/// The fixed frame poses are expressed in.
pub const WORLD_FRAME: &str = "world";

/// The SDK's schema of message type `T` (name, encoding `protobuf`, a
/// serialized `FileDescriptorSet`).
pub fn schema_of<T: Encode>() -> Schema {
    // Every message of `foxglove::messages` has a schema; the fallback keeps
    // this total for a type that would not.
    T::get_schema().unwrap_or_else(|| Schema::new(std::any::type_name::<T>(), "", Vec::new()))
}

/// `msg` serialized as its channel expects it.
pub fn encode<T: Encode>(msg: &T) -> Vec<u8> {
    let mut buf = Vec::with_capacity(msg.encoded_len().unwrap_or(256));
    // Encoding into a growable Vec cannot run out of space, the only way
    // prost's encoder fails.
    let _ = msg.encode(&mut buf);
    buf
}

/// The four derived messages of one telemetry sample (the scene only when
/// the caller asked for it).
pub struct Derived {
    pub pose: PoseInFrame,
    pub tf: FrameTransform,
    pub rays: PointCloud,
    pub scene: Option<SceneUpdate>,
}

/// Everything the Foxglove channels of stream `key` carry for `t`.
pub fn derive(t: &Telemetry, stamp_ns: u64, key: &str, rays: &RayTable, with_scene: bool) -> Derived {
    let base_frame = base_frame(key);
    Derived {
        pose: pose_in_frame(t, stamp_ns),
        tf: frame_transform(t, stamp_ns, &base_frame),
        rays: point_cloud(t, stamp_ns, &base_frame, rays),
        scene: with_scene.then(|| goal_scene(t, stamp_ns, key)),
    }
}

/// The frame of a stream's robot base: `<key>/base`.
pub fn base_frame(key: &str) -> String {
    format!("{key}/base")
}

/// Nanoseconds since the epoch as Foxglove's timestamp (seconds saturate in
/// 2106, when u32 seconds run out).
pub fn timestamp(ns: u64) -> Timestamp {
    let sec = u32::try_from(ns / 1_000_000_000).unwrap_or(u32::MAX);
    Timestamp::new(sec, (ns % 1_000_000_000) as u32)
}

/// Telemetry quaternions are (w, x, y, z); Foxglove's are {x, y, z, w}.
fn quaternion_wxyz(q: [f32; 4]) -> Quaternion {
    Quaternion { x: q[1].into(), y: q[2].into(), z: q[3].into(), w: q[0].into() }
}

fn yaw_quaternion(yaw: f32) -> Quaternion {
    let (s, c) = (0.5 * f64::from(yaw)).sin_cos();
    Quaternion { x: 0.0, y: 0.0, z: s, w: c }
}

fn vector3(v: [f32; 3]) -> Vector3 {
    Vector3 { x: v[0].into(), y: v[1].into(), z: v[2].into() }
}

fn identity_pose() -> Pose {
    Pose { position: Some(vector3([0.0; 3])), orientation: Some(Quaternion { x: 0.0, y: 0.0, z: 0.0, w: 1.0 }) }
}

/// The base pose in the world frame.
pub fn pose_in_frame(t: &Telemetry, stamp_ns: u64) -> PoseInFrame {
    PoseInFrame {
        timestamp: Some(timestamp(stamp_ns)),
        frame_id: WORLD_FRAME.into(),
        pose: Some(Pose { position: Some(vector3(t.base_pos)), orientation: Some(quaternion_wxyz(t.base_quat)) }),
    }
}

/// World to `base_frame` (the stream's base), so the point cloud lands in place.
pub fn frame_transform(t: &Telemetry, stamp_ns: u64, base_frame: &str) -> FrameTransform {
    FrameTransform {
        timestamp: Some(timestamp(stamp_ns)),
        parent_frame_id: WORLD_FRAME.into(),
        child_frame_id: base_frame.into(),
        translation: Some(vector3(t.base_pos)),
        rotation: Some(quaternion_wxyz(t.base_quat)),
    }
}

/// The rays that returned, as xyz float32 points (little-endian, stride 12)
/// in `base_frame`.
pub fn point_cloud(t: &Telemetry, stamp_ns: u64, base_frame: &str, rays: &RayTable) -> PointCloud {
    let points = rays.points(&t.rays);
    let mut bytes = Vec::with_capacity(points.len() * 12);
    for p in &points {
        for v in p {
            bytes.extend_from_slice(&v.to_le_bytes());
        }
    }
    let field = |name: &str, offset: u32| PackedElementField { name: name.into(), offset, r#type: NumericType::Float32 as i32 };
    PointCloud {
        timestamp: Some(timestamp(stamp_ns)),
        frame_id: base_frame.into(),
        pose: Some(identity_pose()),
        point_stride: 12,
        fields: vec![field("x", 0), field("y", 4), field("z", 8)],
        data: bytes.into(),
    }
}

fn entity(id: &str, stamp_ns: u64, cubes: Vec<CubePrimitive>, spheres: Vec<SpherePrimitive>) -> SceneEntity {
    SceneEntity {
        timestamp: Some(timestamp(stamp_ns)),
        frame_id: WORLD_FRAME.into(),
        id: id.into(),
        // Zero lifetime: the entity stays until replaced.
        lifetime: Some(Duration::new(0, 0)),
        frame_locked: false,
        cubes,
        spheres,
        ..Default::default()
    }
}

/// The goal as a green sphere in the world frame (entity `<id_prefix>/goal`).
pub fn goal_scene(t: &Telemetry, stamp_ns: u64, id_prefix: &str) -> SceneUpdate {
    let sphere = SpherePrimitive {
        pose: Some(Pose {
            position: Some(vector3([t.goal_world[0], t.goal_world[1], 0.1])),
            orientation: Some(yaw_quaternion(0.0)),
        }),
        size: Some(vector3([0.2, 0.2, 0.2])),
        color: Some(Color { r: 0.1, g: 0.8, b: 0.2, a: 0.9 }),
    };
    SceneUpdate { deletions: vec![], entities: vec![entity(&format!("{id_prefix}/goal"), stamp_ns, vec![], vec![sphere])] }
}

/// Obstacle boxes as grey cubes in the world frame (entity `obstacles`).
pub fn obstacle_scene(obstacles: &[BoxObstacle], stamp_ns: u64) -> SceneUpdate {
    let cubes = obstacles
        .iter()
        .map(|o| CubePrimitive {
            pose: Some(Pose {
                position: Some(vector3([o.center[0], o.center[1], o.height * 0.5])),
                orientation: Some(yaw_quaternion(o.yaw)),
            }),
            size: Some(vector3([o.half_extents[0] * 2.0, o.half_extents[1] * 2.0, o.height])),
            color: Some(Color { r: 0.55, g: 0.55, b: 0.6, a: 0.8 }),
        })
        .collect();
    SceneUpdate { deletions: vec![], entities: vec![entity("obstacles", stamp_ns, cubes, vec![])] }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::demo::demo_telemetry;
    use foxglove::Decode;

    #[test]
    fn every_schema_is_the_sdks_protobuf_descriptor_with_its_name() {
        for (schema, name) in [
            (schema_of::<PoseInFrame>(), POSE_IN_FRAME),
            (schema_of::<FrameTransform>(), FRAME_TRANSFORM),
            (schema_of::<PointCloud>(), POINT_CLOUD),
            (schema_of::<SceneUpdate>(), SCENE_UPDATE),
        ] {
            assert_eq!(schema.name, name);
            assert_eq!(schema.encoding, "protobuf");
            // A FileDescriptorSet naming the message's file.
            let set = <prost_types::FileDescriptorSet as prost::Message>::decode(schema.data.as_ref()).expect("descriptor");
            let short = name.trim_start_matches("foxglove.");
            assert!(set.file.iter().any(|f| f.message_type.iter().any(|m| m.name() == short)), "{name}");
        }
    }

    #[test]
    fn messages_round_trip_through_the_sdks_decoder() {
        let rays = RayTable::builtin();
        let t = demo_telemetry(0, 7, &rays);
        let stamp = 1_700_000_000_123_456_789;
        let d = derive(&t, stamp, "lpnav/demo/telemetry/demo-0", &rays, true);
        let pose = PoseInFrame::decode(encode(&d.pose).as_slice()).expect("pose");
        let position = pose.pose.and_then(|p| p.position).expect("position");
        assert_eq!(position.x as f32, t.base_pos[0]);
        assert_eq!(pose.timestamp, Some(Timestamp::new(1_700_000_000, 123_456_789)));
        let cloud = PointCloud::decode(encode(&d.rays).as_slice()).expect("cloud");
        assert_eq!(cloud.data.len(), rays.points(&t.rays).len() * 12);
        assert_eq!(cloud.frame_id, "lpnav/demo/telemetry/demo-0/base");
        let scene = SceneUpdate::decode(encode(&d.scene.expect("scene asked for")).as_slice()).expect("scene");
        assert_eq!(scene.entities[0].id, "lpnav/demo/telemetry/demo-0/goal");
    }
}
