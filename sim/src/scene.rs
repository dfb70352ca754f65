//! Builds the MuJoCo scenes from the installed menagerie G1.
//!
//! * The **training model** starts from the menagerie's `g1_mjx.xml`
//!   (primitive capsule/box colliders, explicit foot-floor contact pairs),
//!   strips the visual meshes and the sensor block (we read state directly),
//!   and adds the floor, a pool of obstacle boxes and the foot/floor pairs.
//!   Each foot also carries the mesh model's four 5 mm corner spheres
//!   ([`POINT_FOOT_PREFIX`]), parked [`PARKED_FOOT_LIFT_M`] up inside the leg
//!   with floor pairs of their own, so that domain randomisation can swap
//!   the foot's contact shape per episode without a second model
//!   ([`crate::randomize`]); parked, they touch nothing. No mesh is loaded, so it compiles in milliseconds and copies cheaply
//!   (each env owns a copy so its obstacles can move).
//! * The **mesh model** is the menagerie `g1.xml` with the same floor and
//!   obstacle pool: for pictures and for the speed comparison of
//!   `lpnav bench sim`.
//!
//! Geom groups: 0 floor, 1 obstacles, 2 robot visuals, 3/4 robot colliders.
//! Rays see group 1 only; the robot's colliders gain contact affinity with
//! the obstacles at load time (see [`crate::robot`]).
use lpnav_mujoco::{MjError, Model};
use std::path::{Path, PathBuf};

/// Geom group of the floor.
pub const FLOOR_GROUP: i32 = 0;
/// Geom group of obstacle boxes (the only group the ToF rays see).
pub const OBSTACLE_GROUP: i32 = 1;
/// Contact bit shared by obstacles (contype) and robot colliders (conaffinity).
pub const OBSTACLE_CONTACT_BIT: i32 = 2;
/// Name prefix of pooled obstacle geoms: `obstacle_00`, `obstacle_01`, ...
pub const OBSTACLE_PREFIX: &str = "obstacle_";
/// Name infix of the training model's corner-sphere feet:
/// `left_foot_point1_collision` .. `right_foot_point4_collision`.
pub const POINT_FOOT_PREFIX: &str = "_foot_point";
/// How far above their place (in the foot's frame) the contact shape not in
/// use is parked: inside the shank, out of the floor's reach while the robot
/// stands.
pub const PARKED_FOOT_LIFT_M: f64 = 0.3;

#[derive(Debug, thiserror::Error)]
pub enum SceneError {
    #[error(
        "G1 model not found at {0}: run `scripts/setup.sh` (installs the menagerie G1 into .deps/assets), \
         or set LPNAV_ASSETS to a folder holding unitree_g1/"
    )]
    AssetsMissing(PathBuf),
    #[error("reading {path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("the menagerie file {path} no longer has the shape lpnav expects: {what}")]
    UnexpectedXml { path: PathBuf, what: &'static str },
    #[error(transparent)]
    MuJoCo(#[from] MjError),
}

/// Where the menagerie G1 lives: `$LPNAV_ASSETS/unitree_g1` at run time, else
/// the path cargo was configured with at build time, else `.deps/assets`.
pub fn g1_dir() -> PathBuf {
    let base = std::env::var("LPNAV_ASSETS")
        .ok()
        .or_else(|| option_env!("LPNAV_ASSETS").map(String::from))
        .unwrap_or_else(|| concat!(env!("CARGO_MANIFEST_DIR"), "/../.deps/assets").into());
    PathBuf::from(base).join("unitree_g1")
}

fn read(path: &Path) -> Result<String, SceneError> {
    std::fs::read_to_string(path).map_err(|source| SceneError::Io { path: path.into(), source })
}

fn obstacle_pool_xml(pool: usize) -> String {
    // Parked far away and tiny; reset moves the ones a layout uses.
    let mut s = String::new();
    // Each obstacle is the one geom of a mocap body: MuJoCo caches the
    // orientation of world-body geoms at compile time, while a mocap body's
    // pose is state that a reset restores from the model.
    for i in 0..pool {
        s.push_str(&format!(
            "    <body name=\"{OBSTACLE_PREFIX}{i:02}\" mocap=\"true\" pos=\"{} 500 -5\">\n      \
             <geom name=\"{OBSTACLE_PREFIX}{i:02}\" type=\"box\" size=\"0.01 0.01 0.01\" \
             group=\"{OBSTACLE_GROUP}\" contype=\"{OBSTACLE_CONTACT_BIT}\" conaffinity=\"0\" condim=\"3\" \
             rgba=\"0.75 0.45 0.25 1\"/>\n    </body>\n",
            500 + 2 * i
        ));
    }
    s
}

fn between<'a>(text: &'a str, open: &str, close: &str) -> Option<&'a str> {
    let a = text.find(open)?;
    let b = text[a..].find(close)? + a + close.len();
    Some(&text[a..b])
}

/// Value of attribute `name` in the XML element text `element`.
fn attribute<'a>(element: &'a str, name: &str) -> Option<&'a str> {
    let key = format!(" {name}=\"");
    let a = element.find(&key)? + key.len();
    Some(&element[a..a + element[a..].find('"')?])
}

/// The mesh G1's foot: its corner spheres' radius and their centres in the
/// ankle-roll frame (the same for both feet), read from `g1.xml`.
fn mesh_foot_points(dir: &Path) -> Result<(String, Vec<[f64; 3]>), SceneError> {
    let path = dir.join("g1.xml");
    let text = read(&path)?;
    let unexpected = |what| SceneError::UnexpectedXml { path: path.clone(), what };
    let default = between(&text, "<default class=\"foot\">", "</default>").ok_or(unexpected("no foot default class"))?;
    let radius = attribute(default, "size").ok_or(unexpected("the foot default class has no size"))?.to_string();
    let body = between(&text, "<body name=\"left_ankle_roll_link\"", "</body>").ok_or(unexpected("no left_ankle_roll_link body"))?;
    let mut points = vec![];
    for line in body.lines().filter(|l| l.contains("class=\"foot\"")) {
        let pos = attribute(line, "pos").ok_or(unexpected("a foot geom has no pos"))?;
        let v: Vec<f64> = pos.split_whitespace().filter_map(|x| x.parse().ok()).collect();
        points.push(<[f64; 3]>::try_from(v.as_slice()).map_err(|_| unexpected("a foot geom's pos is not 3 numbers"))?);
    }
    if points.is_empty() {
        return Err(unexpected("the left foot has no foot-class geoms"));
    }
    Ok((radius, points))
}

/// XML text of the training scene with `pool` obstacle boxes.
pub fn training_scene_xml(pool: usize) -> Result<String, SceneError> {
    let dir = g1_dir();
    let robot_path = dir.join("g1_mjx.xml");
    if !robot_path.is_file() {
        return Err(SceneError::AssetsMissing(dir));
    }
    let robot = read(&robot_path)?;
    let scene_path = dir.join("scene_mjx.xml");
    let scene = read(&scene_path)?;
    let contact = between(&scene, "<contact>", "</contact>")
        .ok_or(SceneError::UnexpectedXml { path: scene_path.clone(), what: "no <contact> block" })?;
    // The point feet meet the floor as the capsules do: the same pair
    // stiffness and friction (randomisation scales both alike).
    let capsule_pair = between(contact, "<pair name=\"left_foot1_floor\"", "/>")
        .ok_or(SceneError::UnexpectedXml { path: scene_path.clone(), what: "no left_foot1_floor pair" })?;
    let pair_attr = |name| {
        attribute(capsule_pair, name)
            .ok_or(SceneError::UnexpectedXml { path: scene_path.clone(), what: "the left_foot1_floor pair lacks solref or friction" })
    };
    let (solref, friction) = (pair_attr("solref")?, pair_attr("friction")?);
    let (radius, points) = mesh_foot_points(&dir)?;
    let mut point_pairs = String::new();
    for side in ["left", "right"] {
        for i in 1..=points.len() {
            point_pairs.push_str(&format!(
                "    <pair name=\"{side}{POINT_FOOT_PREFIX}{i}_floor\" geom1=\"{side}{POINT_FOOT_PREFIX}{i}_collision\" \
                 geom2=\"floor\" solref=\"{solref}\" friction=\"{friction}\" condim=\"3\"/>\n"
            ));
        }
    }
    let contact = contact.replace("</contact>", &format!("{point_pairs}  </contact>"));
    let mut out = String::with_capacity(robot.len());
    let mut in_sensor = false;
    for line in robot.lines() {
        let t = line.trim_start();
        if t.starts_with("<sensor>") {
            in_sensor = true;
        }
        let skip = in_sensor || t.starts_with("<mesh ") || (t.starts_with("<geom") && t.contains("class=\"visual\""));
        if t.starts_with("</sensor>") {
            in_sensor = false;
        }
        if skip {
            continue;
        }
        if t.starts_with("</worldbody>") {
            out.push_str("    <geom name=\"floor\" size=\"0 0 0.01\" type=\"plane\" group=\"0\" rgba=\"0.35 0.4 0.45 1\"/>\n");
            out.push_str(&obstacle_pool_xml(pool));
        }
        if t.starts_with("</mujoco>") {
            out.push_str(&contact);
            out.push('\n');
        }
        out.push_str(line);
        out.push('\n');
        for side in ["left", "right"] {
            if t.starts_with(&format!("<geom name=\"{side}_foot_box_collision\"")) {
                for (i, p) in points.iter().enumerate() {
                    out.push_str(&format!(
                        "                  <geom name=\"{side}{POINT_FOOT_PREFIX}{}_collision\" type=\"sphere\" size=\"{radius}\" \
                         pos=\"{} {} {}\" group=\"3\"/>\n",
                        i + 1,
                        p[0],
                        p[1],
                        p[2] + PARKED_FOOT_LIFT_M
                    ));
                }
            }
        }
    }
    if !out.contains(&format!("right{POINT_FOOT_PREFIX}1_collision")) {
        return Err(SceneError::UnexpectedXml { path: robot_path, what: "no right_foot_box_collision geom to put the point feet beside" });
    }
    if !out.contains("name=\"floor\"") {
        return Err(SceneError::UnexpectedXml { path: robot_path, what: "no </worldbody>" });
    }
    Ok(out)
}

/// XML text of the menagerie mesh G1 in the same floor + obstacle scene.
pub fn mesh_scene_xml(pool: usize) -> Result<String, SceneError> {
    let dir = g1_dir();
    if !dir.join("g1.xml").is_file() {
        return Err(SceneError::AssetsMissing(dir));
    }
    Ok(format!(
        "<mujoco model=\"lpnav g1 mesh scene\">\n  <include file=\"g1.xml\"/>\n  <worldbody>\n    \
         <geom name=\"floor\" size=\"0 0 0.05\" type=\"plane\" group=\"0\"/>\n{}  </worldbody>\n</mujoco>\n",
        obstacle_pool_xml(pool)
    ))
}

/// Compiles the training scene once and caches it as `.mjb` under
/// `cache_dir`; later calls (every actor process) load the compiled file.
pub fn load_training_model(pool: usize, cache_dir: &Path) -> Result<Model, SceneError> {
    let xml = training_scene_xml(pool)?;
    // The cache key covers the generated XML, so a changed pool size or a
    // different menagerie version recompiles.
    let key = {
        let mut h: u64 = 0xcbf29ce484222325;
        for b in xml.bytes() {
            h = (h ^ b as u64).wrapping_mul(0x100000001b3);
        }
        h
    };
    std::fs::create_dir_all(cache_dir).map_err(|source| SceneError::Io { path: cache_dir.into(), source })?;
    let mjb = cache_dir.join(format!("g1_train_{pool}_{key:016x}.mjb"));
    if mjb.is_file() {
        if let Ok(m) = Model::from_mjb(&mjb) {
            return Ok(m);
        }
    }
    let model = Model::from_xml_string(&xml, g1_dir())?;
    model.save_mjb(&mjb)?;
    Ok(model)
}

/// Loads the mesh scene from XML (slow: ~1 s, for pictures and benchmarks).
pub fn load_mesh_model(pool: usize) -> Result<Model, SceneError> {
    Ok(Model::from_xml_string(&mesh_scene_xml(pool)?, g1_dir())?)
}

/// Default cache directory for compiled models: `.deps/cache` in the repo.
pub fn default_cache_dir() -> PathBuf {
    std::env::var("LPNAV_CACHE").map(PathBuf::from).unwrap_or_else(|_| g1_dir().join("../../cache"))
}
