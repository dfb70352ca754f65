//! Foxglove's standard schemas, as JSON-encoded MCAP messages
//! (`message_encoding = "json"`, `schema encoding = "jsonschema"`), built from
//! [`Telemetry`]: the base pose ([`pose_in_frame`]), the world-to-base
//! transform ([`frame_transform`]), the ray returns as a point cloud in the
//! base frame ([`point_cloud`]) and the goal and obstacles as a scene
//! ([`goal_scene`], [`obstacle_scene`]).
//!
//! The schemas below are written from the field lists of Foxglove's message
//! reference, trimmed to what a viewer needs to validate and display them.
use crate::rays::RayTable;
use lpnav_proto::layout::BoxObstacle;
use lpnav_proto::messages::Telemetry;
use serde_json::{json, Value};

pub const POSE_IN_FRAME: &str = "foxglove.PoseInFrame";
pub const FRAME_TRANSFORM: &str = "foxglove.FrameTransform";
pub const POINT_CLOUD: &str = "foxglove.PointCloud";
pub const SCENE_UPDATE: &str = "foxglove.SceneUpdate";

/// The fixed frame poses are expressed in.
pub const WORLD_FRAME: &str = "world";

/// Foxglove's `NumericType.FLOAT32`.
const FLOAT32: u32 = 7;

fn time_schema() -> Value {
    json!({"type": "object", "title": "time", "properties": {
        "sec": {"type": "integer", "minimum": 0},
        "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}
    }})
}

fn vector3_schema() -> Value {
    json!({"type": "object", "title": "foxglove.Vector3", "properties": {
        "x": {"type": "number"}, "y": {"type": "number"}, "z": {"type": "number"}
    }})
}

fn quaternion_schema() -> Value {
    json!({"type": "object", "title": "foxglove.Quaternion", "properties": {
        "x": {"type": "number"}, "y": {"type": "number"}, "z": {"type": "number"}, "w": {"type": "number"}
    }})
}

fn pose_schema() -> Value {
    json!({"type": "object", "title": "foxglove.Pose", "properties": {
        "position": vector3_schema(), "orientation": quaternion_schema()
    }})
}

fn color_schema() -> Value {
    json!({"type": "object", "title": "foxglove.Color", "properties": {
        "r": {"type": "number"}, "g": {"type": "number"}, "b": {"type": "number"}, "a": {"type": "number"}
    }})
}

/// JSON schema text for one of the four schema names above.
pub fn schema(name: &str) -> Option<String> {
    let value = match name {
        POSE_IN_FRAME => json!({
            "title": POSE_IN_FRAME, "description": "A timestamped pose in a named frame", "type": "object",
            "properties": {"timestamp": time_schema(), "frame_id": {"type": "string"}, "pose": pose_schema()}
        }),
        FRAME_TRANSFORM => json!({
            "title": FRAME_TRANSFORM, "description": "Transform from a parent frame to a child frame", "type": "object",
            "properties": {
                "timestamp": time_schema(), "parent_frame_id": {"type": "string"}, "child_frame_id": {"type": "string"},
                "translation": vector3_schema(), "rotation": quaternion_schema()
            }
        }),
        POINT_CLOUD => json!({
            "title": POINT_CLOUD, "description": "Points packed as a byte buffer", "type": "object",
            "properties": {
                "timestamp": time_schema(), "frame_id": {"type": "string"}, "pose": pose_schema(),
                "point_stride": {"type": "integer", "minimum": 0},
                "fields": {"type": "array", "items": {"type": "object", "title": "foxglove.PackedElementField", "properties": {
                    "name": {"type": "string"}, "offset": {"type": "integer", "minimum": 0},
                    "type": {"type": "integer", "title": "foxglove.NumericType"}
                }}},
                "data": {"type": "string", "contentEncoding": "base64"}
            }
        }),
        SCENE_UPDATE => {
            let primitive = json!({"type": "object", "properties": {
                "pose": pose_schema(), "size": vector3_schema(), "color": color_schema()
            }});
            let any_array = json!({"type": "array", "items": {"type": "object"}});
            json!({
                "title": SCENE_UPDATE, "description": "Entities to add to or delete from a 3D scene", "type": "object",
                "properties": {
                    "deletions": {"type": "array", "items": {"type": "object", "title": "foxglove.SceneEntityDeletion", "properties": {
                        "timestamp": time_schema(), "type": {"type": "integer"}, "id": {"type": "string"}
                    }}},
                    "entities": {"type": "array", "items": {"type": "object", "title": "foxglove.SceneEntity", "properties": {
                        "timestamp": time_schema(), "frame_id": {"type": "string"}, "id": {"type": "string"},
                        "lifetime": {"type": "object", "title": "duration", "properties": {
                            "sec": {"type": "integer"}, "nsec": {"type": "integer"}
                        }},
                        "frame_locked": {"type": "boolean"},
                        "metadata": any_array, "arrows": any_array,
                        "cubes": {"type": "array", "items": primitive},
                        "spheres": {"type": "array", "items": primitive},
                        "cylinders": any_array, "lines": any_array, "triangles": any_array,
                        "texts": any_array, "models": any_array
                    }}}
                }
            })
        }
        _ => return None,
    };
    Some(value.to_string())
}

fn time(ns: u64) -> Value {
    json!({"sec": ns / 1_000_000_000, "nsec": ns % 1_000_000_000})
}

/// Telemetry quaternions are (w, x, y, z); Foxglove's are {x, y, z, w}.
fn quaternion_wxyz(q: [f32; 4]) -> Value {
    json!({"x": q[1], "y": q[2], "z": q[3], "w": q[0]})
}

fn vector3(v: [f32; 3]) -> Value {
    json!({"x": v[0], "y": v[1], "z": v[2]})
}

fn identity_pose() -> Value {
    json!({"position": vector3([0.0; 3]), "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}})
}

/// The base pose in the world frame.
pub fn pose_in_frame(t: &Telemetry, stamp_ns: u64) -> Value {
    json!({
        "timestamp": time(stamp_ns),
        "frame_id": WORLD_FRAME,
        "pose": {"position": vector3(t.base_pos), "orientation": quaternion_wxyz(t.base_quat)}
    })
}

/// World to `base_frame` (the stream's base), so the point cloud lands in place.
pub fn frame_transform(t: &Telemetry, stamp_ns: u64, base_frame: &str) -> Value {
    json!({
        "timestamp": time(stamp_ns),
        "parent_frame_id": WORLD_FRAME,
        "child_frame_id": base_frame,
        "translation": vector3(t.base_pos),
        "rotation": quaternion_wxyz(t.base_quat)
    })
}

/// The rays that returned, as xyz float32 points in `base_frame`.
pub fn point_cloud(t: &Telemetry, stamp_ns: u64, base_frame: &str, rays: &RayTable) -> Value {
    let points = rays.points(&t.rays);
    let mut bytes = Vec::with_capacity(points.len() * 12);
    for p in &points {
        for v in p {
            bytes.extend_from_slice(&v.to_le_bytes());
        }
    }
    json!({
        "timestamp": time(stamp_ns),
        "frame_id": base_frame,
        "pose": identity_pose(),
        "point_stride": 12,
        "fields": [
            {"name": "x", "offset": 0, "type": FLOAT32},
            {"name": "y", "offset": 4, "type": FLOAT32},
            {"name": "z", "offset": 8, "type": FLOAT32}
        ],
        "data": base64(&bytes)
    })
}

fn entity(id: &str, stamp_ns: u64, cubes: Vec<Value>, spheres: Vec<Value>) -> Value {
    json!({
        "timestamp": time(stamp_ns), "frame_id": WORLD_FRAME, "id": id,
        "lifetime": {"sec": 0, "nsec": 0}, "frame_locked": false,
        "metadata": [], "arrows": [], "cubes": cubes, "spheres": spheres,
        "cylinders": [], "lines": [], "triangles": [], "texts": [], "models": []
    })
}

/// The goal as a green sphere in the world frame (entity `<id_prefix>/goal`).
pub fn goal_scene(t: &Telemetry, stamp_ns: u64, id_prefix: &str) -> Value {
    let sphere = json!({
        "pose": {"position": vector3([t.goal_world[0], t.goal_world[1], 0.1]),
                 "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}},
        "size": vector3([0.2, 0.2, 0.2]),
        "color": {"r": 0.1, "g": 0.8, "b": 0.2, "a": 0.9}
    });
    json!({"deletions": [], "entities": [entity(&format!("{id_prefix}/goal"), stamp_ns, vec![], vec![sphere])]})
}

/// Obstacle boxes as grey cubes in the world frame (entity `obstacles`).
pub fn obstacle_scene(obstacles: &[BoxObstacle], stamp_ns: u64) -> Value {
    let cubes = obstacles
        .iter()
        .map(|o| {
            let (s, c) = (o.yaw * 0.5).sin_cos();
            json!({
                "pose": {"position": vector3([o.center[0], o.center[1], o.height * 0.5]),
                         "orientation": {"x": 0.0, "y": 0.0, "z": s, "w": c}},
                "size": vector3([o.half_extents[0] * 2.0, o.half_extents[1] * 2.0, o.height]),
                "color": {"r": 0.55, "g": 0.55, "b": 0.6, "a": 0.8}
            })
        })
        .collect();
    json!({"deletions": [], "entities": [entity("obstacles", stamp_ns, cubes, vec![])]})
}

/// Standard base64 with padding (what JSON-encoded `bytes` fields use).
pub fn base64(bytes: &[u8]) -> String {
    const ALPHABET: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut out = String::with_capacity(bytes.len().div_ceil(3) * 4);
    for chunk in bytes.chunks(3) {
        let b = [chunk[0], *chunk.get(1).unwrap_or(&0), *chunk.get(2).unwrap_or(&0)];
        let n = (u32::from(b[0]) << 16) | (u32::from(b[1]) << 8) | u32::from(b[2]);
        for i in 0..4 {
            if i <= chunk.len() {
                out.push(ALPHABET[((n >> (18 - 6 * i)) & 63) as usize] as char);
            } else {
                out.push('=');
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn base64_matches_rfc4648_vectors() {
        for (input, expected) in
            [("", ""), ("f", "Zg=="), ("fo", "Zm8="), ("foo", "Zm9v"), ("foob", "Zm9vYg=="), ("fooba", "Zm9vYmE="), ("foobar", "Zm9vYmFy")]
        {
            assert_eq!(base64(input.as_bytes()), expected);
        }
    }

    #[test]
    fn every_schema_is_json_with_its_title() {
        for name in [POSE_IN_FRAME, FRAME_TRANSFORM, POINT_CLOUD, SCENE_UPDATE] {
            let text = schema(name).unwrap();
            let v: Value = serde_json::from_str(&text).unwrap();
            assert_eq!(v["title"], name);
        }
        assert!(schema("foxglove.Nope").is_none());
    }
}
