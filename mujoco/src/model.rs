use crate::{check_version, ffi, MjError};
use std::ffi::{CStr, CString};
use std::path::Path;
use std::ptr::NonNull;

/// MuJoCo object types used for name lookups.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ObjType {
    Body,
    Joint,
    Geom,
    Site,
    Actuator,
    Sensor,
    Key,
}

impl ObjType {
    fn raw(self) -> i32 {
        (match self {
            ObjType::Body => ffi::mjtObj_mjOBJ_BODY,
            ObjType::Joint => ffi::mjtObj_mjOBJ_JOINT,
            ObjType::Geom => ffi::mjtObj_mjOBJ_GEOM,
            ObjType::Site => ffi::mjtObj_mjOBJ_SITE,
            ObjType::Actuator => ffi::mjtObj_mjOBJ_ACTUATOR,
            ObjType::Sensor => ffi::mjtObj_mjOBJ_SENSOR,
            ObjType::Key => ffi::mjtObj_mjOBJ_KEY,
        }) as i32
    }
}

/// A compiled MuJoCo model (`mjModel`), freed on drop.
///
/// Each model carries an identity drawn from a process-wide counter, so a
/// [`Data`](crate::Data) made from it can tell it from any other model,
/// also from a new one that the allocator placed at a dropped model's address.
pub struct Model {
    ptr: NonNull<ffi::mjModel>,
    id: u64,
}

/// The identity of a new model; never 0 and never reused within a process.
fn next_model_id() -> u64 {
    use std::sync::atomic::{AtomicU64, Ordering};
    static NEXT: AtomicU64 = AtomicU64::new(1);
    NEXT.fetch_add(1, Ordering::Relaxed)
}

impl Model {
    fn wrap(ptr: NonNull<ffi::mjModel>) -> Self {
        Model { ptr, id: next_model_id() }
    }
}

// SAFETY: see the crate docs: MuJoCo never writes to a model during
// simulation, and all mutation in this layer goes through `&mut self`.
unsafe impl Send for Model {}
unsafe impl Sync for Model {}

fn c_path(path: &Path) -> Result<CString, MjError> {
    CString::new(path.to_string_lossy().as_bytes()).map_err(|_| MjError::BadPath(path.display().to_string()))
}

/// A model array of `n` rows of `w` values, as a slice.
///
/// # Safety
/// `ptr` must point to at least `n * w` initialised elements owned by the model.
unsafe fn rows<'a, T>(ptr: *const T, n: i64, w: usize) -> &'a [T] {
    if ptr.is_null() || n <= 0 {
        return &[];
    }
    std::slice::from_raw_parts(ptr, n as usize * w)
}

/// # Safety
/// As [`rows`], and the caller must hold the model exclusively.
unsafe fn rows_mut<'a, T>(ptr: *mut T, n: i64, w: usize) -> &'a mut [T] {
    if ptr.is_null() || n <= 0 {
        return &mut [];
    }
    std::slice::from_raw_parts_mut(ptr, n as usize * w)
}

macro_rules! model_array {
    ($(#[$doc:meta])* $name:ident, $name_mut:ident, $field:ident, $count:ident, $width:expr, $t:ty) => {
        model_array!($(#[$doc])* $name, $field, $count, $width, $t);
        /// Writable: a parameter MuJoCo reads as a value, never as an index
        /// or a size, so any value keeps every access in bounds.
        pub fn $name_mut(&mut self) -> &mut [$t] {
            let (ptr, n) = (self.raw().$field, self.raw().$count);
            // SAFETY: MuJoCo allocates `$count * $width` entries for this
            // field; `&mut self` gives exclusive access.
            unsafe { rows_mut(ptr, n, $width) }
        }
    };
    // Read-only: ids, addresses and type codes that MuJoCo uses to index
    // other arrays (or dispatch tables), so a wrong value would make the C
    // code read out of bounds.
    ($(#[$doc:meta])* $name:ident, $field:ident, $count:ident, $width:expr, $t:ty) => {
        $(#[$doc])*
        pub fn $name(&self) -> &[$t] {
            let m = self.raw();
            // SAFETY: MuJoCo allocates `$count * $width` entries for this field.
            unsafe { rows(m.$field, m.$count, $width) }
        }
    };
}

impl Model {
    /// Loads and compiles an MJCF file; MuJoCo's parser/compiler message
    /// becomes the error text.
    pub fn from_xml(path: impl AsRef<Path>) -> Result<Self, MjError> {
        check_version()?;
        let path = path.as_ref();
        let c = c_path(path)?;
        let mut err = vec![0 as std::os::raw::c_char; 1024];
        // SAFETY: valid C string, null VFS, error buffer of the given length.
        let ptr = unsafe { ffi::mj_loadXML(c.as_ptr(), std::ptr::null(), err.as_mut_ptr(), err.len() as i32) };
        // SAFETY: MuJoCo NUL-terminates within the buffer.
        let message = unsafe { CStr::from_ptr(err.as_ptr()) }.to_string_lossy().into_owned();
        NonNull::new(ptr).map(Model::wrap).ok_or_else(|| MjError::Load {
            path: path.display().to_string(),
            message: if message.is_empty() { "MuJoCo gave no reason".into() } else { message },
        })
    }

    /// Loads an MJCF document held in memory. `dir` is where relative asset
    /// paths (meshes) resolve from: the XML is written there as a temporary file.
    pub fn from_xml_string(xml: &str, dir: impl AsRef<Path>) -> Result<Self, MjError> {
        let dir = dir.as_ref();
        let tmp = dir.join(format!(".lpnav-{}-{}.xml", std::process::id(), unique()));
        std::fs::write(&tmp, xml).map_err(|e| MjError::Load { path: tmp.display().to_string(), message: e.to_string() })?;
        let out = Self::from_xml(&tmp);
        let _ = std::fs::remove_file(&tmp);
        out
    }

    /// Loads a compiled model written by [`save_mjb`](Self::save_mjb).
    pub fn from_mjb(path: impl AsRef<Path>) -> Result<Self, MjError> {
        check_version()?;
        let path = path.as_ref();
        if !path.is_file() {
            return Err(MjError::Load { path: path.display().to_string(), message: "no such file".into() });
        }
        let c = c_path(path)?;
        // SAFETY: valid C string, null VFS.
        let ptr = unsafe { ffi::mj_loadModel(c.as_ptr(), std::ptr::null()) };
        NonNull::new(ptr).map(Model::wrap).ok_or_else(|| MjError::Load {
            path: path.display().to_string(),
            message: "not a compiled MuJoCo 4.0 model (corrupt, truncated or from another version)".into(),
        })
    }

    /// Writes the compiled model (`.mjb`), atomically (temp file + rename).
    pub fn save_mjb(&self, path: impl AsRef<Path>) -> Result<(), MjError> {
        let path = path.as_ref();
        // Unique per process *and* per call: test threads of one process
        // compile the same scene at once, and a shared temp name let one
        // thread rename away the file the other was about to rename.
        static SAVES: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
        let n = SAVES.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let tmp = path.with_extension(format!("mjb.tmp{}-{n}", std::process::id()));
        let c = c_path(&tmp)?;
        // SAFETY: valid model and path; null buffer means "write to file".
        unsafe { ffi::mj_saveModel(self.ptr.as_ptr(), c.as_ptr(), std::ptr::null_mut(), 0) };
        if !tmp.is_file() {
            return Err(MjError::Save { path: path.display().to_string(), message: "MuJoCo wrote no file".into() });
        }
        std::fs::rename(&tmp, path).map_err(|e| MjError::Save { path: path.display().to_string(), message: e.to_string() })
    }

    /// An independent deep copy (obstacles can then be moved per env).
    pub fn try_clone(&self) -> Option<Self> {
        // SAFETY: null destination asks MuJoCo to allocate the copy.
        NonNull::new(unsafe { ffi::mj_copyModel(std::ptr::null_mut(), self.ptr.as_ptr()) }).map(Model::wrap)
    }

    pub fn as_ptr(&self) -> *const ffi::mjModel {
        self.ptr.as_ptr()
    }

    /// The C struct, for reading sizes and options.
    pub fn raw(&self) -> &ffi::mjModel {
        // SAFETY: the pointer is valid for the lifetime of self.
        unsafe { self.ptr.as_ref() }
    }

    /// The identity [`Data`](crate::Data) checks its model against.
    pub fn identity(&self) -> u64 {
        self.id
    }

    /// The C struct, for writing options and parameters in place.
    ///
    /// # Safety
    /// The safe accessors of this model and of every [`Data`](crate::Data)
    /// made from it trust the sizes (`nq`, `ngeom`, ...), the array pointers
    /// and the index arrays (addresses, ids, types) of the struct. The caller
    /// must change none of them, only values MuJoCo reads as parameters
    /// (options, gains, sizes of geoms).
    pub unsafe fn raw_mut(&mut self) -> &mut ffi::mjModel {
        // SAFETY: exclusive borrow of self; the caller keeps the invariants above.
        unsafe { self.ptr.as_mut() }
    }

    pub fn nq(&self) -> usize {
        self.raw().nq as usize
    }
    pub fn nv(&self) -> usize {
        self.raw().nv as usize
    }
    pub fn nu(&self) -> usize {
        self.raw().nu as usize
    }
    pub fn nbody(&self) -> usize {
        self.raw().nbody as usize
    }
    pub fn ngeom(&self) -> usize {
        self.raw().ngeom as usize
    }
    pub fn njnt(&self) -> usize {
        self.raw().njnt as usize
    }
    pub fn nkey(&self) -> usize {
        self.raw().nkey as usize
    }
    pub fn timestep(&self) -> f64 {
        self.raw().opt.timestep
    }
    pub fn set_timestep(&mut self, dt: f64) {
        // SAFETY: the timestep is an option, not a size or an index.
        unsafe { self.raw_mut().opt.timestep = dt };
    }
    /// Bytes the model occupies in memory.
    pub fn size_bytes(&self) -> i64 {
        // SAFETY: valid model.
        unsafe { ffi::mj_sizeModel(self.ptr.as_ptr()) }
    }

    /// Id of a named object, or None.
    pub fn id(&self, kind: ObjType, name: &str) -> Option<usize> {
        let c = CString::new(name).ok()?;
        // SAFETY: valid model and C string.
        let id = unsafe { ffi::mj_name2id(self.ptr.as_ptr(), kind.raw(), c.as_ptr()) };
        (id >= 0).then_some(id as usize)
    }

    /// Name of an object, or None if it has none.
    pub fn name(&self, kind: ObjType, id: usize) -> Option<String> {
        // SAFETY: mj_id2name returns NULL for bad ids or unnamed objects.
        let p = unsafe { ffi::mj_id2name(self.ptr.as_ptr(), kind.raw(), id as i32) };
        (!p.is_null()).then(|| unsafe { CStr::from_ptr(p) }.to_string_lossy().into_owned())
    }

    model_array!(/// Geom positions in their body frame, 3 per geom.
        geom_pos, geom_pos_mut, geom_pos, ngeom, 3, f64);
    model_array!(/// Geom orientations (w, x, y, z), 4 per geom.
        geom_quat, geom_quat_mut, geom_quat, ngeom, 4, f64);
    model_array!(/// Geom size parameters, 3 per geom (box: half sizes).
        geom_size, geom_size_mut, geom_size, ngeom, 3, f64);
    model_array!(/// Bounding-sphere radius per geom (broadphase).
        geom_rbound, geom_rbound_mut, geom_rbound, ngeom, 1, f64);
    model_array!(/// Local bounding box (centre, half sizes), 6 per geom (broadphase).
        geom_aabb, geom_aabb_mut, geom_aabb, ngeom, 6, f64);
    model_array!(/// Geom group per geom (ray masks, contact classification).
        geom_group, geom_group, ngeom, 1, i32);
    model_array!(/// Body id owning each geom.
        geom_bodyid, geom_bodyid, ngeom, 1, i32);
    model_array!(/// Geom type per geom (mjtGeom).
        geom_type, geom_type, ngeom, 1, i32);
    model_array!(/// Contact type bits per geom.
        geom_contype, geom_contype_mut, geom_contype, ngeom, 1, i32);
    model_array!(/// Contact affinity bits per geom.
        geom_conaffinity, geom_conaffinity_mut, geom_conaffinity, ngeom, 1, i32);
    model_array!(/// Geom colours, 4 per geom.
        geom_rgba, geom_rgba_mut, geom_rgba, ngeom, 4, f32);
    model_array!(/// Friction (sliding, torsional, rolling), 3 per geom.
        geom_friction, geom_friction_mut, geom_friction, ngeom, 3, f64);
    model_array!(/// First geom of each explicit contact pair (`<contact><pair>`).
        pair_geom1, pair_geom1, npair, 1, i32);
    model_array!(/// Second geom of each explicit contact pair.
        pair_geom2, pair_geom2, npair, 1, i32);
    model_array!(/// Friction of each explicit contact pair (tangent 1, tangent 2,
        /// spin, roll 1, roll 2), 5 per pair: a pair's contact takes these,
        /// not its geoms' `geom_friction`.
        pair_friction, pair_friction_mut, pair_friction, npair, 5, f64);
    model_array!(/// Contact softness of each explicit pair (time constant s, damping
        /// ratio), 2 per pair.
        pair_solref, pair_solref_mut, pair_solref, npair, 2, f64);
    model_array!(/// Address of each joint's first qpos entry.
        jnt_qposadr, jnt_qposadr, njnt, 1, i32);
    model_array!(/// Address of each joint's first dof.
        jnt_dofadr, jnt_dofadr, njnt, 1, i32);
    model_array!(/// Joint type per joint (mjtJoint).
        jnt_type, jnt_type, njnt, 1, i32);
    model_array!(/// Joint axis in the joint's body frame, 3 per joint.
        jnt_axis, jnt_axis, njnt, 3, f64);
    model_array!(/// Joint limits, 2 per joint.
        jnt_range, jnt_range_mut, jnt_range, njnt, 2, f64);
    model_array!(/// Actuator force limits declared on each joint, 2 per joint.
        jnt_actfrcrange, jnt_actfrcrange_mut, jnt_actfrcrange, njnt, 2, f64);
    model_array!(/// Body positions relative to the parent (for mocap bodies: the pose `mj_resetData` restores).
        body_pos, body_pos_mut, body_pos, nbody, 3, f64);
    model_array!(/// Body orientations relative to the parent (w, x, y, z).
        body_quat, body_quat_mut, body_quat, nbody, 4, f64);
    model_array!(/// Mocap index of each body (-1 = not a mocap body).
        body_mocapid, body_mocapid, nbody, 1, i32);
    model_array!(/// Mass per body.
        body_mass, body_mass_mut, body_mass, nbody, 1, f64);
    model_array!(/// Armature per dof.
        dof_armature, dof_armature_mut, dof_armature, nv, 1, f64);
    model_array!(/// Damping per dof.
        dof_damping, dof_damping_mut, dof_damping, nv, 1, f64);
    model_array!(/// Dry friction (frictionloss) per dof, N m.
        dof_frictionloss, dof_frictionloss_mut, dof_frictionloss, nv, 1, f64);
    model_array!(/// Transmission target (joint id, unused) per actuator.
        actuator_trnid, actuator_trnid, nu, 2, i32);
    model_array!(/// Gain parameters, 10 per actuator.
        actuator_gainprm, actuator_gainprm_mut, actuator_gainprm, nu, 10, f64);
    model_array!(/// Bias parameters, 10 per actuator.
        actuator_biasprm, actuator_biasprm_mut, actuator_biasprm, nu, 10, f64);
    model_array!(/// Force limits, 2 per actuator.
        actuator_forcerange, actuator_forcerange_mut, actuator_forcerange, nu, 2, f64);
    model_array!(/// Control limits, 2 per actuator.
        actuator_ctrlrange, actuator_ctrlrange_mut, actuator_ctrlrange, nu, 2, f64);

    /// qpos of keyframe `key`.
    pub fn key_qpos(&self, key: usize) -> Option<&[f64]> {
        let nq = self.nq();
        let m = self.raw();
        if key >= self.nkey() {
            return None;
        }
        // SAFETY: key_qpos holds nkey * nq entries.
        Some(unsafe { std::slice::from_raw_parts(m.key_qpos.add(key * nq), nq) })
    }

    /// Moves/resizes a box geom of the world body and keeps the broadphase
    /// bounds consistent. MuJoCo caches the orientation of world-body geoms
    /// at compile time, so only translation and size take effect here; for
    /// rotated obstacles use [`set_mocap_box`](Self::set_mocap_box).
    pub fn set_box_geom(&mut self, geom: usize, pos: [f64; 3], half: [f64; 3]) {
        self.geom_pos_mut()[3 * geom..3 * geom + 3].copy_from_slice(&pos);
        self.set_box_size(geom, half);
    }

    /// Resizes a box geom and updates its bounding sphere and AABB.
    pub fn set_box_size(&mut self, geom: usize, half: [f64; 3]) {
        self.geom_size_mut()[3 * geom..3 * geom + 3].copy_from_slice(&half);
        self.geom_rbound_mut()[geom] = (half[0] * half[0] + half[1] * half[1] + half[2] * half[2]).sqrt();
        self.geom_aabb_mut()[6 * geom..6 * geom + 6].copy_from_slice(&[0.0, 0.0, 0.0, half[0], half[1], half[2]]);
    }

    /// Resizes the box geom of a mocap `body` and stores its pose as the
    /// body's default (what a new `Data` starts from). A live `Data` takes
    /// the pose through [`Data::set_mocap_pose`]. Obstacle layouts then change
    /// per episode without recompiling.
    pub fn set_mocap_box(&mut self, body: usize, geom: usize, pos: [f64; 3], yaw: f64, half: [f64; 3]) {
        let (s, c) = (0.5 * yaw).sin_cos();
        self.body_pos_mut()[3 * body..3 * body + 3].copy_from_slice(&pos);
        self.body_quat_mut()[4 * body..4 * body + 4].copy_from_slice(&[c, 0.0, 0.0, s]);
        self.set_box_size(geom, half);
    }
}

fn unique() -> u64 {
    use std::sync::atomic::{AtomicU64, Ordering};
    static N: AtomicU64 = AtomicU64::new(0);
    N.fetch_add(1, Ordering::Relaxed)
}

impl Drop for Model {
    fn drop(&mut self) {
        // SAFETY: we own the model.
        unsafe { ffi::mj_deleteModel(self.ptr.as_ptr()) }
    }
}

impl std::fmt::Debug for Model {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Model")
            .field("nq", &self.nq())
            .field("nv", &self.nv())
            .field("nu", &self.nu())
            .field("ngeom", &self.ngeom())
            .finish()
    }
}
