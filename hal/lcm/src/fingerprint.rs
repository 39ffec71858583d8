//! lcm-gen type fingerprints (as lcm-gen 1.5.3 computes them), computed at compile time.
//!
//! A fingerprint has two parts: the per-struct *base hash* lcm-gen computes from the member
//! names, primitive type names and dimensions, and the *recursive* part the generated code adds
//! at run time (base plus the fingerprints of nested struct members, rotated left by one bit per
//! nesting level). Both are `const fn`s here, so every message type's fingerprint is a constant.

/// Nesting depth beyond which a definition is rejected (at compile time for constants).
pub const MAX_NESTING_DEPTH: usize = 16;

/// One dimension of an array member: a literal size or the name of an earlier integer member.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Dim {
    /// `T a[12]`: the size is a constant (lcm-gen mode 0).
    Fixed(usize),
    /// `T a[n]`: the size is the member named here (lcm-gen mode 1).
    Variable(&'static str),
}

/// The type of a member: a primitive by its lcm name, or a nested struct.
#[derive(Clone, Copy, Debug)]
pub enum MemberType {
    /// `int8_t int16_t int32_t int64_t byte float double string boolean`.
    Primitive(&'static str),
    /// A nested struct, encoded inline without its own fingerprint.
    Struct(&'static StructDef),
}

/// One member of an lcm struct, in declaration order.
#[derive(Clone, Copy, Debug)]
pub struct Member {
    /// The member name as written in the `.lcm` file.
    pub name: &'static str,
    /// Its type.
    pub ty: MemberType,
    /// Array dimensions, outermost first (empty for a scalar).
    pub dims: &'static [Dim],
}

/// An lcm struct definition: what the fingerprint is computed from.
#[derive(Clone, Copy, Debug)]
pub struct StructDef {
    /// The struct's name (not hashed; used to break recursion cycles).
    pub name: &'static str,
    /// Members in declaration order.
    pub members: &'static [Member],
}

/// `v = ((v << 8) ^ (v >> 55)) + c`, in wrapping signed 64-bit arithmetic with an arithmetic
/// right shift; `c` is a C `char`, signed as on x86-64.
const fn update(v: i64, c: u8) -> i64 {
    ((v << 8) ^ (v >> 55)).wrapping_add(c as i8 as i64)
}

/// Hash the length (as a C `char`) and then every byte of `s`.
const fn update_bytes(mut v: i64, s: &[u8]) -> i64 {
    v = update(v, s.len() as u8);
    let mut i = 0;
    while i < s.len() {
        v = update(v, s[i]);
        i += 1;
    }
    v
}

/// Hash the decimal spelling of `n`, as lcm-gen hashes the size string `"12"`.
const fn update_decimal(v: i64, n: usize) -> i64 {
    let mut digits = [0u8; 20];
    let mut len = 0;
    let mut rest = n;
    loop {
        digits[len] = b'0' + (rest % 10) as u8;
        len += 1;
        rest /= 10;
        if rest == 0 {
            break;
        }
    }
    let mut spelled = [0u8; 20];
    let mut i = 0;
    while i < len {
        spelled[i] = digits[len - 1 - i];
        i += 1;
    }
    let (used, _) = spelled.split_at(len);
    update_bytes(v, used)
}

/// lcm-gen's base hash of a struct (`lcm_struct_hash`): member names, primitive type names and
/// dimensions; the struct's own name and nested types' names are not hashed.
pub const fn base_hash(def: &StructDef) -> u64 {
    let mut v: i64 = 0x1234_5678;
    let mut m = 0;
    while m < def.members.len() {
        let member = &def.members[m];
        v = update_bytes(v, member.name.as_bytes());
        if let MemberType::Primitive(type_name) = member.ty {
            v = update_bytes(v, type_name.as_bytes());
        }
        v = update(v, member.dims.len() as u8);
        let mut d = 0;
        while d < member.dims.len() {
            match member.dims[d] {
                Dim::Fixed(n) => {
                    v = update(v, 0);
                    v = update_decimal(v, n);
                }
                Dim::Variable(name) => {
                    v = update(v, 1);
                    v = update_bytes(v, name.as_bytes());
                }
            }
            d += 1;
        }
        m += 1;
    }
    v as u64
}

const fn same_name(a: &str, b: &str) -> bool {
    let (a, b) = (a.as_bytes(), b.as_bytes());
    if a.len() != b.len() {
        return false;
    }
    let mut i = 0;
    while i < a.len() {
        if a[i] != b[i] {
            return false;
        }
        i += 1;
    }
    true
}

const fn recursive(
    def: &StructDef,
    parents: &[&'static str; MAX_NESTING_DEPTH],
    depth: usize,
) -> u64 {
    let mut i = 0;
    while i < depth {
        if same_name(parents[i], def.name) {
            return 0;
        }
        i += 1;
    }
    assert!(
        depth < MAX_NESTING_DEPTH,
        "lcm struct nesting deeper than MAX_NESTING_DEPTH"
    );
    let mut chain = *parents;
    chain[depth] = def.name;
    let mut h = base_hash(def);
    let mut m = 0;
    while m < def.members.len() {
        if let MemberType::Struct(child) = def.members[m].ty {
            h = h.wrapping_add(recursive(child, &chain, depth + 1));
        }
        m += 1;
    }
    h.rotate_left(1)
}

/// The wire fingerprint of a top-level message: `rotl1(base + Σ fingerprint(nested))`, with a
/// struct already on the nesting path contributing 0 (as lcm-gen's generated code does).
pub const fn fingerprint(def: &StructDef) -> u64 {
    recursive(def, &[""; MAX_NESTING_DEPTH], 0)
}
