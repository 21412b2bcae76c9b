"""Generate the hostile-URDF corpus in tests/data/hostile_urdf/ (files are committed).

Run from anywhere: ``python tests/data/make_hostile_urdf.py``. It rewrites every
``*.urdf`` there and ``expected.json``, which maps each file to the URDFError subclass it
must raise (``null``: it must load to a Robot) and a substring the message must contain
(the element it names), plus the joints to lock.

``python tests/data/make_hostile_urdf.py --survey`` instead feeds each file to plain
Pinocchio (``buildModelFromXML``) and to ``yourdfpy.URDF.load`` in a subprocess each,
and prints what they did without tddob's checks (crash, exception, silent acceptance).
Entity files are surveyed with the entity pointing at a token file in a temp dir.
The two largest cases (an oversized file, too many links) are made at test time.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent / "hostile_urdf"

INERTIA = 'ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"'
LIMIT = 'lower="-1.5" upper="1.5" effort="10" velocity="2"'


def inertial(mass: str = "1.0", inertia: str = INERTIA, xyz: str = "0 0 0.1",
             rpy: str = "0 0 0") -> str:
    return (f'<inertial><origin xyz="{xyz}" rpy="{rpy}"/><mass value="{mass}"/>'
            f'<inertia {inertia}/></inertial>')


def link(name: str, body: str | None = None, extra: str = "") -> str:
    body = inertial() if body is None else body
    return f'  <link name="{name}">{body}{extra}</link>\n'


def joint(name: str, parent: str, child: str, jtype: str = "revolute", axis: str = "0 1 0",
          xyz: str = "0 0 0.2", rpy: str = "0 0 0", limit: str | None = LIMIT,
          extra: str = "") -> str:
    lim = "" if limit is None else f"<limit {limit}/>"
    ax = "" if axis is None else f'<axis xyz="{axis}"/>'
    return (f'  <joint name="{name}" type="{jtype}"><parent link="{parent}"/>'
            f'<child link="{child}"/><origin xyz="{xyz}" rpy="{rpy}"/>{ax}{lim}{extra}'
            "</joint>\n")


def robot(*parts: str, name: str = "hostile", head: str = '<?xml version="1.0"?>\n') -> str:
    return f'{head}<robot name="{name}">\n{"".join(parts)}</robot>\n'


def arm(l1: str | None = None, l2: str | None = None, j1: dict | None = None,
        j2: dict | None = None, extra: str = "", **kw: str) -> str:
    """The valid baseline: base -j1-> l1 -j2-> l2 -tool(fixed)-> tool."""
    return robot(link("base", ""), joint("j1", "base", "l1", **(j1 or {})),
                 link("l1", l1), joint("j2", "l1", "l2", **(j2 or {})), link("l2", l2),
                 joint("tool_joint", "l2", "tool", "fixed", axis=None, limit=None),
                 link("tool", ""), extra, **kw)


def cases() -> dict[str, tuple[str | bytes, str | None, str, list[str]]]:
    """name -> (content, expected error class or None, message substring, locked)."""
    c: dict[str, tuple[str | bytes, str | None, str, list[str]]] = {}

    def add(name, content, err, match="", locked=()):
        c[name] = (content, err, match, list(locked))

    ok = arm()
    # ---- baseline and harmless oddities: these must load
    add("ok_baseline", ok, None)
    add("ok_unknown_tags", arm(extra='  <gazebo reference="l1"><mu1>0.2</mu1></gazebo>\n'
                               '  <transmission name="t"><type>x</type></transmission>\n'
                               '  <sensor name="s"/>\n'), None)
    add("ok_unknown_tag_in_link", arm(l1=inertial() + "<whatever a='1'/><visual><geometry>"
                                      "<box size='1 1 1'/></geometry></visual>"), None)
    add("ok_mimic_on_fixed", arm().replace('type="fixed">', 'type="fixed"><mimic joint="j1"/>'),
        None)
    add("ok_mimic_locked", arm(j2={"extra": '<mimic joint="j1" multiplier="2"/>'}), None,
        locked=["j2"])
    add("ok_nonunit_axis", arm(j1={"axis": "0 2 0"}), None)
    add("ok_mesh_inside", arm(l1=inertial() + '<visual><geometry><mesh filename='
                              '"meshes/l1.stl"/></geometry></visual>'), None)
    add("ok_mesh_package", arm(l1=inertial() + '<visual><geometry><mesh filename='
                               '"package://hostile_urdf/meshes/l1.stl"/></geometry></visual>'),
        None)
    add("ok_xinclude_not_processed", arm(extra='  <xi:include xmlns:xi="http://www.w3.org/2001/'
                                         'XInclude" href="/etc/passwd" parse="text"/>\n'), None)
    add("ok_continuous_no_limit", arm(j1={"jtype": "continuous", "limit": None}), None)
    add("ok_bom", "\ufeff" + ok, None)

    # ---- bytes and XML
    add("xml_empty", "", "URDFParseError", "empty")
    add("xml_whitespace_only", "  \n\t\n", "URDFParseError", "empty")
    add("xml_truncated_mid_tag", ok[: len(ok) // 2], "URDFParseError", "malformed XML")
    add("xml_truncated_no_end", ok.replace("</robot>\n", ""), "URDFParseError", "malformed XML")
    add("xml_garbage", "<<<>>> not xml at all &&&", "URDFParseError", "malformed XML")
    add("xml_not_utf8", ok.replace('name="hostile"', 'name="hostile_\xe9'"\"").encode("latin-1"),
        "URDFParseError", "UTF-8")
    add("xml_utf16", ok.encode("utf-16"), "URDFParseError", "UTF-8")
    add("xml_declares_latin1", ok.replace('version="1.0"', 'version="1.0" encoding="ISO-8859-1"'),
        "URDFParseError", "encoding")
    add("xml_root_not_robot", ok.replace("<robot", "<sdf").replace("</robot>", "</sdf>"),
        "URDFParseError", "<sdf>")
    add("xml_root_namespaced", ok.replace('<robot name="hostile">',
                                          '<robot xmlns="http://x.org/r" name="hostile">'),
        "URDFParseError", "root element")
    add("xml_deep_nesting", robot(link("base", "<a>" * 5000 + "</a>" * 5000)),
        "URDFParseError", "malformed XML")
    add("xml_unclosed_attribute", ok.replace('<mass value="1.0"/>', '<mass value="1.0/>', 1),
        "URDFParseError", "malformed XML")
    add("xml_duplicate_attribute", ok.replace('<mass value="1.0"/>',
                                              '<mass value="1.0" value="2"/>', 1),
        "URDFParseError", "malformed XML")
    add("xml_unexpanded_xacro", ok.replace('value="1.0"', 'value="${m1}"', 1).replace(
        '<robot name="hostile">', '<robot xmlns:xacro="http://www.ros.org/wiki/xacro" '
        'name="hostile"><xacro:property name="m1" value="1"/>'), "InertialError", "l1")

    # ---- DTDs and entities: refused before parsing, never expanded
    add("dtd_xxe_passwd", '<?xml version="1.0"?>\n<!DOCTYPE robot [<!ENTITY x SYSTEM '
        '"file:///etc/passwd">]>\n' + robot(link("base", ""), joint("j1", "base", "&x;"),
                                            link("l1"), head=""),
        "URDFParseError", "DOCTYPE")
    add("dtd_xxe_in_attribute", '<!DOCTYPE r [<!ENTITY x SYSTEM "/etc/passwd">]>'
        + ok.replace('<?xml version="1.0"?>\n', "").replace('name="hostile"', 'name="&x;"'),
        "URDFParseError", "DOCTYPE")
    add("dtd_parameter_entity", '<!DOCTYPE r [<!ENTITY % p SYSTEM "file:///etc/passwd"> %p;]>\n'
        + ok.replace('<?xml version="1.0"?>\n', ""), "URDFParseError", "DOCTYPE")
    laughs = ['<!ENTITY lol0 "lol">'] + [
        f'<!ENTITY lol{i} "{("&lol" + str(i - 1) + ";") * 10}">' for i in range(1, 10)]
    add("dtd_billion_laughs", f'<!DOCTYPE robot [{"".join(laughs)}]>\n'
        + ok.replace('<?xml version="1.0"?>\n', "").replace('name="hostile"', 'name="&lol9;"'),
        "URDFParseError", "DOCTYPE")
    add("dtd_external_http", '<!DOCTYPE robot SYSTEM "http://evil.example/robot.dtd">\n'
        + ok.replace('<?xml version="1.0"?>\n', ""), "URDFParseError", "DOCTYPE")
    add("dtd_lowercase_doctype", '<!doctype robot>\n' + ok.replace('<?xml version="1.0"?>\n', ""),
        "URDFParseError", "DOCTYPE")

    # ---- the tree
    add("tree_zero_links", robot(), "URDFStructureError", "no <link>")
    add("tree_only_joints", robot(joint("j1", "a", "b")), "URDFStructureError", "no <link>")
    add("tree_missing_parent_link", arm(j2={}).replace('<parent link="l1"/>',
                                                       '<parent link="nowhere"/>'),
        "URDFStructureError", "nowhere")
    add("tree_missing_child_link", arm().replace('<child link="l2"/>', '<child link="ghost"/>'),
        "URDFStructureError", "ghost")
    add("tree_no_parent_element", arm().replace('<parent link="l1"/>', ""),
        "URDFStructureError", "j2")
    add("tree_no_child_element", arm().replace('<child link="l1"/>', ""),
        "URDFStructureError", "j1")
    add("tree_duplicate_link", arm(extra=link("l1")), "URDFStructureError", "l1")
    add("tree_duplicate_joint", arm(extra=link("l3") + joint("j2", "l2", "l3")),
        "URDFStructureError", "j2")
    add("tree_child_of_two_joints", arm(extra=joint("j3", "base", "l2")),
        "URDFStructureError", "l2")
    add("tree_cycle_detached", arm(extra=link("a") + link("b") + joint("ja", "a", "b")
                                   + joint("jb", "b", "a")), "URDFStructureError", "cycle")
    add("tree_two_roots", arm(extra=link("island")), "URDFStructureError", "island")
    add("tree_self_loop", arm(extra=link("me") + joint("jme", "me", "me")),
        "URDFStructureError", "me")
    add("tree_link_no_name", arm(extra="  <link/>\n"), "URDFStructureError", "<link>")
    add("tree_joint_no_name", arm().replace('<joint name="j2"', "<joint"),
        "URDFStructureError", "<joint>")
    add("tree_robot_no_name", ok.replace('<robot name="hostile">', "<robot>"),
        "URDFStructureError", "<robot>")

    # ---- joint types
    add("joint_unknown_type", arm(j2={"jtype": "ball"}), "URDFStructureError", "j2")
    add("joint_type_capitalised", arm(j1={"jtype": "Revolute"}), "URDFStructureError", "j1")
    add("joint_no_type", arm().replace('type="revolute"', "", 1), "URDFStructureError", "j1")
    add("joint_floating_root", arm(j1={"jtype": "floating", "limit": None}),
        "FloatingBaseError", "j1")
    add("joint_planar_root", arm(j1={"jtype": "planar", "limit": None}),
        "FloatingBaseError", "j1")
    add("joint_floating_mid_chain", arm(j2={"jtype": "floating", "limit": None}),
        "FloatingBaseError", "j2")
    add("joint_mimic", arm(j2={"extra": '<mimic joint="j1" multiplier="-1"/>'}), None)
    add("joint_mimic_below", arm(j1={"extra": '<mimic joint="j2"/>'}), "MimicJointError",
        "lies below it")
    add("joint_mimic_chain", arm(j2={"extra": '<mimic joint="j1"/>'}).replace(
        '<link name="tool">', '<link name="tool">' + inertial()).replace(
        'type="fixed"><parent link="l2"/>', 'type="revolute"><parent link="l2"/>').replace(
        '<child link="tool"/><origin xyz="0 0 0.2" rpy="0 0 0"/></joint>',
        '<child link="tool"/><origin xyz="0 0 0.2" rpy="0 0 0"/><axis xyz="0 1 0"/>'
        f'<limit {LIMIT}/><mimic joint="j2"/></joint>'), "MimicJointError", "a chain of mimics")
    add("joint_mimic_size", arm(j2={"jtype": "continuous", "limit": None,
                                    "extra": '<mimic joint="j1"/>'}), "MimicJointError",
        "differ in size")
    add("ok_dummy_inertia_on_fixed_root", arm().replace(
        '<link name="base">', '<link name="base"><inertial><mass value="1e-6"/><inertia '
        'ixx="1e-6" ixy="1e-6" ixz="1e-6" iyy="1e-6" iyz="1e-6" izz="1e-6"/></inertial>', 1),
        None)
    add("joint_mimic_missing_target", arm(j2={"extra": '<mimic joint="nope"/>'}),
        "MimicJointError", "j2")
    add("joint_no_movable_single_link", robot(link("base")), "NoMovableJointError", "<robot>")
    add("joint_no_movable_all_fixed", arm(j1={"jtype": "fixed"}, j2={"jtype": "fixed"}),
        "NoMovableJointError", "<robot>")

    # ---- numbers in joints
    add("num_inf_origin", arm(j1={"xyz": "0 0 inf"}), "URDFStructureError", "j1")
    add("num_nan_rpy", arm(j2={"rpy": "nan 0 0"}), "URDFStructureError", "j2")
    add("num_overflow_origin", arm(j2={"xyz": "0 0 1e999"}), "URDFStructureError", "j2")
    add("num_origin_two_numbers", arm(j1={"xyz": "0 0"}), "URDFStructureError", "j1")
    add("num_origin_four_numbers", arm(j1={"xyz": "0 0 0 0"}), "URDFStructureError", "j1")
    add("num_origin_text", arm(j1={"xyz": "zero zero one"}), "URDFStructureError", "j1")
    add("axis_zero", arm(j2={"axis": "0 0 0"}), "URDFStructureError", "j2")
    add("axis_inf", arm(j2={"axis": "0 inf 0"}), "URDFStructureError", "j2")
    add("axis_nan", arm(j1={"axis": "nan 1 0"}), "URDFStructureError", "j1")
    add("axis_hex", arm(j1={"axis": "0 0x1 0"}), "URDFStructureError", "j1")
    add("axis_huge", arm(j1={"axis": "0 1e200 0"}), "URDFStructureError",
        "joint 'j1' <axis>: axis [0.0, 1e+200, 0.0] overflows when normalised")
    add("joint_origin_huge", arm(j2={"xyz": "1e200 0 0"}), "SingularMassMatrixError",
        "is not finite (the masses or inertias overflow double precision)")
    add("limit_lower_gt_upper", arm(j2={"limit": 'lower="2" upper="-2" effort="1" velocity="1"'}),
        "URDFStructureError", "j2")
    add("limit_nan", arm(j1={"limit": 'lower="nan" upper="1" effort="1" velocity="1"'}),
        "URDFStructureError", "j1")
    add("limit_text", arm(j1={"limit": 'lower="-1" upper="one" effort="1" velocity="1"'}),
        "URDFStructureError", "j1")
    add("limit_negative_effort", arm(j1={"limit": 'lower="-1" upper="1" effort="-5" '
                                         'velocity="1"'}), "URDFStructureError", "effort")
    add("limit_missing_effort", arm(j1={"limit": 'lower="-1" upper="1" velocity="1"'}),
        "URDFStructureError", "effort")
    add("limit_missing_on_revolute", arm(j2={"limit": None}), "URDFStructureError", "j2")

    # ---- mass and inertia
    add("mass_nan", arm(l1=inertial(mass="nan")), "InertialError", "l1")
    add("mass_negative", arm(l2=inertial(mass="-1")), "InertialError", "l2")
    add("mass_inf", arm(l1=inertial(mass="inf")), "InertialError", "l1")
    add("mass_overflow", arm(l1=inertial(mass="1e400")), "InertialError", "l1")
    add("mass_text", arm(l1=inertial(mass="abc")), "InertialError", "l1")
    add("mass_padded", arm(l2=inertial(mass=" 5 ")), "InertialError", "l2")
    add("mass_underscore", arm(l2=inertial(mass="1_0")), "InertialError", "l2")
    add("mass_no_value", arm(l1=inertial().replace('<mass value="1.0"/>', "<mass/>")),
        "InertialError", "l1")
    add("mass_no_element", arm(l1=inertial().replace('<mass value="1.0"/>', "")),
        "InertialError", "l1")
    add("inertia_no_element", arm(l1=inertial().replace(f"<inertia {INERTIA}/>", "")),
        "InertialError", "l1")
    add("inertia_missing_attr", arm(l1=inertial(inertia='ixx="0.01" iyy="0.01" izz="0.01"')),
        "InertialError", "l1")
    add("inertia_negative_eigenvalue", arm(l1=inertial(
        inertia='ixx="-0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"')),
        "InertialError", "link 'l1' <inertial> <inertia>: not positive semi-definite")
    add("inertia_indefinite_offdiag", arm(l2=inertial(
        inertia='ixx="0.01" ixy="0.5" ixz="0" iyy="0.01" iyz="0" izz="0.01"')),
        "InertialError", "link 'l2' <inertial> <inertia>: not positive semi-definite "
        "(eigenvalues [-0.49")
    add("inertia_triangle_violation", arm(l1=inertial(
        inertia='ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="1.0"')),
        "InertialError", "link 'l1' <inertial> <inertia>: principal moments violate the "
        "triangle inequality")
    add("inertia_nan", arm(l1=inertial(
        inertia='ixx="nan" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"')),
        "InertialError", "l1")
    add("inertia_text", arm(l2=inertial(
        inertia='ixx="big" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"')),
        "InertialError", "l2")
    add("inertial_origin_inf", arm(l1=inertial(xyz="0 0 -inf")), "InertialError", "l1")
    add("inertial_rpy_text", arm(l2=inertial(rpy="a b c")), "InertialError", "l2")

    # ---- singular M(q)
    # the messages name the check: a massless subtree is found in the file (<= 0), not
    # only by the mass matrix's factorisation afterwards
    add("singular_massless_tip", arm(l2=""), "SingularMassMatrixError",
        "joint 'j2': moves no mass (the subtree from link 'l2' has no <inertial> mass)")
    add("singular_all_massless", arm(l1="", l2=""), "SingularMassMatrixError",
        "moves no mass")
    add("singular_zero_mass_tip", arm(l2=inertial(mass="0", inertia=INERTIA.replace(
        "0.01", "0"))), "SingularMassMatrixError", "joint 'j2': moves no mass")
    add("singular_point_mass_on_axis", arm(l2=inertial(
        xyz="0 0 0", inertia='ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"'), l1=inertial(
        xyz="0 0 0", inertia='ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"'),
        j2={"xyz": "0 0 0"}), "SingularMassMatrixError", "singular")
    add("ok_massless_but_locked", arm(l2=""), None, locked=["j2"])

    # ---- mesh and texture paths (checked as strings, never opened)
    def mesh(fn: str, tag: str = "mesh") -> str:
        if tag == "texture":
            return arm(l1=inertial() + f'<visual><geometry><box size="1 1 1"/></geometry>'
                       f'<material name="m"><texture filename="{fn}"/></material></visual>')
        return arm(l1=inertial() + f'<visual><geometry><mesh filename="{fn}"/></geometry>'
                   "</visual>")

    add("mesh_package_dotdot", mesh("package://hostile_urdf/../../../../etc/passwd"),
        "MeshPathError", "escapes")
    add("mesh_package_name_dotdot", mesh("package://../etc/passwd"), "MeshPathError", "package")
    add("mesh_relative_dotdot", mesh("../../../../../../etc/passwd"), "MeshPathError", "..")
    add("mesh_relative_dotdot_inner", mesh("meshes/../../secret.stl"), "MeshPathError", "..")
    add("mesh_absolute_outside", mesh("/etc/passwd"), "MeshPathError", "absolute")
    add("mesh_file_uri_outside", mesh("file:///etc/passwd"), "MeshPathError", "absolute")
    add("mesh_http", mesh("http://evil.example/arm.stl"), "MeshPathError", "http")
    add("mesh_collision_escape", arm(l2=inertial() + '<collision><geometry><mesh filename='
                                     '"package://x/../../../etc/shadow"/></geometry></collision>'),
        "MeshPathError", "escapes")
    add("mesh_texture_escape", mesh("../../../../etc/passwd", tag="texture"),
        "MeshPathError", "texture")
    add("mesh_no_filename", arm(l1=inertial() + "<visual><geometry><mesh/></geometry></visual>"),
        "URDFStructureError", "<mesh>")
    return c


def write() -> None:
    HERE.mkdir(parents=True, exist_ok=True)
    for old in HERE.glob("*.urdf"):
        old.unlink()
    manifest = {}
    for name, (content, err, match, locked) in sorted(cases().items()):
        data = content if isinstance(content, bytes) else content.encode("utf-8")
        (HERE / f"{name}.urdf").write_bytes(data)
        manifest[f"{name}.urdf"] = {"error": err, "match": match, "locked": locked}
    (HERE / "expected.json").write_text(json.dumps(manifest, indent=1, sort_keys=True) + "\n")
    print(f"wrote {len(manifest)} files to {HERE}")


# ------------------------------------------------------------------ seeded mutations
#: the categories of :func:`mutations`, and whether every file of one must be refused
#: (True) or may load (False: the mutation can leave a valid URDF)
MUTATION_CATEGORIES = {
    "truncation": False, "byte_flip": False, "bad_value": False, "duplicate_name": True,
    "cycle": True, "two_roots": True, "missing_link": True, "deep_chain": False,
    "huge_name": False, "non_utf8": True, "bom": False, "entity": True, "bad_inertia": True,
    "zero_axis": True, "mimic_loop": True, "delete_element": False, "unicode_number": True,
    "whitespace": False,
}
BAD_VALUES = ["nan", "inf", "-inf", "-1", "0", "", "abc", "1e400", " 5 ", "1e300", "-1e-300",
              "0 0 0", "1 2", "1 2 3 4", "nan 0 0", "0 0 1e999", "1_0", "0x10", "\uff15",
              "1\u00a00 0", "1e-320", "+.5", "-.0", "5.", "1e+3", "\u0661", "1,5", "0b1",
              "../../../../etc/passwd", "package://x/../../etc/passwd", "/etc/passwd",
              "http://evil.example/m.stl", "revolute", "floating", "\u00e9\u4e2d", "j1",
              "base", "l1"]


def _chain(depth: int, movable: int = 2) -> str:
    parts = [link("base", "")]
    for i in range(1, depth):
        rev = i <= movable
        parts.append(joint(f"c{i}", "base" if i == 1 else f"k{i - 1}", f"k{i}",
                           "revolute" if rev else "fixed", axis="0 1 0" if rev else None,
                           limit=LIMIT if rev else None, xyz="0 0 0.01"))
        parts.append(link(f"k{i}"))
    return robot(*parts, name="chain")


def mutations(seed: int = 14, per_category: int = 26) -> dict[str, tuple[str, bytes]]:
    """A seeded corpus of mutated URDFs: name -> (category, bytes); ``per_category`` each.

    Made at test time (not committed): the same seed gives the same files. Every
    mutation starts from the valid baseline :func:`arm` (or a chain, for deep chains).
    """
    import random
    import re

    rng = random.Random(seed)
    base = arm()
    attrs = list(re.finditer(r'(\w+)="([^"]*)"', base))
    out: dict[str, tuple[str, bytes]] = {}
    names = ["base", "l1", "l2", "tool"]
    jnames = ["j1", "j2", "tool_joint"]
    for cat in MUTATION_CATEGORIES:
        for k in range(per_category):
            text: str | bytes = base
            if cat == "truncation":
                b = base.encode()
                text = b[:rng.randrange(1, len(b) - 1)]
            elif cat == "byte_flip":
                b = bytearray(base.encode())
                for _ in range(rng.randint(1, 6)):
                    i = rng.randrange(len(b))
                    b[i] ^= 1 << rng.randrange(8)
                text = bytes(b)
            elif cat == "bad_value":
                m = rng.choice(attrs)
                text = base[:m.start(2)] + rng.choice(BAD_VALUES) + base[m.end(2):]
            elif cat == "duplicate_name":
                if k % 2:  # a second link named like an existing one
                    text = base.replace('name="l2"', f'name="{rng.choice(["base", "l1"])}"', 1)
                else:  # a joint named like another joint
                    a, b2 = rng.sample(jnames, 2)
                    text = base.replace(f'joint name="{a}"', f'joint name="{b2}"', 1)
            elif cat == "cycle":
                child = rng.choice(["l1", "l2", "tool"])
                parent = rng.choice(["l2", "tool"])
                text = base.replace("</robot>", joint("loop", parent, child) + "</robot>")
                if child == "base" or parent == child:
                    text = base.replace("</robot>", joint("loop", "tool", "l1") + "</robot>")
            elif cat == "two_roots":
                text = base.replace("</robot>", link(f"stray{k}") + "</robot>")
            elif cat == "missing_link":
                role = rng.choice(["parent", "child"])
                j = rng.choice(jnames)
                pat = re.compile(rf'(<joint name="{j}"[^>]*>.*?<{role} link=")([^"]*)(")')
                text = pat.sub(lambda m, k=k: m.group(1) + f"ghost{k}" + m.group(3), base, 1)
            elif cat == "deep_chain":
                depth = rng.choice([50, 500, 999, 1000, 1001, 1002, 1500, 3000, 3772, 4100,
                                    4999, 5001])
                text = _chain(depth)
            elif cat == "huge_name":
                n = rng.choice([300, 5000, 100_000])
                target = rng.choice(names + jnames + ["hostile"])
                key = f'name="{target}"'
                huge = "".join(rng.choice("ab_\u00e9") for _ in range(n))
                text = base.replace(key, f'name="{huge}"')
                if target in names + jnames:  # keep the references consistent
                    text = text.replace(f'link="{target}"', f'link="{huge}"')
            elif cat == "non_utf8":
                b = base.encode()
                i = rng.randrange(len(b))
                bad = rng.choice([b"\xff", b"\xc3", b"\xe9", b"\x80\x80", b"\xed\xa0\x80"])
                text = b[:i] + bad + b[i:]
            elif cat == "bom":
                head = rng.choice(["", '<?xml version="1.0"?>\n',
                                   '<?xml version="1.0" encoding="UTF-8"?>\n',
                                   '<?xml version="1.0" encoding="latin-1"?>\n',
                                   '<?xml-stylesheet type="text/xsl" href="s.xsl"?>\n'])
                body = base.split("\n", 1)[1]
                bom = rng.choice([b"\xef\xbb\xbf", b"\xef\xbb\xbf\xef\xbb\xbf", b"\xff\xfe"])
                text = bom + (head + body).encode()
            elif cat == "entity":
                decl = rng.choice([
                    '<!DOCTYPE robot [<!ENTITY x "1.0">]>',
                    '<!DOCTYPE robot [<!ENTITY xxe SYSTEM "file:///etc/passwd">]>',
                    '<!DOCTYPE robot SYSTEM "http://evil.example/r.dtd">',
                    '<!DOCTYPE robot [<!ENTITY a "aaaa"><!ENTITY b "&a;&a;&a;&a;">]>',
                    '<!doctype robot>', '<! DOCTYPE robot>'])
                text = base.replace('<?xml version="1.0"?>\n',
                                    '<?xml version="1.0"?>\n' + decl + "\n")
                text = text.replace('name="hostile"', rng.choice(
                    ['name="&x;"', 'name="&xxe;"', 'name="hostile"', 'name="&b;"']))
            elif cat == "bad_inertia":
                bad = rng.choice([
                    'ixx="-0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"',
                    'ixx="0.01" ixy="0.5" ixz="0" iyy="0.01" iyz="0" izz="0.01"',
                    'ixx="1" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"',
                    'ixx="nan" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"',
                    'ixx="1e300" ixy="0" ixz="0" iyy="1e300" iyz="0" izz="1e300"',
                    'ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0"'])
                which = rng.choice(["l1", "l2"])
                text = arm(**{which: inertial(inertia=bad)}) if k % 3 else arm(
                    **{which: inertial(mass=rng.choice(["-1", "1e308", "2e9", "nan"]))})
            elif cat == "zero_axis":
                ax = rng.choice(["0 0 0", "0 0 1e-12", "-0 0 0", "0.0 0.0 0.0"])
                text = arm(**{rng.choice(["j1", "j2"]): {"axis": ax}})
            elif cat == "mimic_loop":
                m1 = '<mimic joint="j2" multiplier="1" offset="0"/>'
                m2 = '<mimic joint="j1" multiplier="-1" offset="0"/>'
                # j1 mimics j2, below it (and j2 mimics j1 back every other file); j2
                # alone mimicking j1 is a valid mimic joint now
                text = arm(j1={"extra": m1}, j2={"extra": m2} if k % 2 else None)
            elif cat == "delete_element":
                tags = re.findall(r"<(origin|axis|limit|mass|inertia|inertial|parent|child)\b",
                                  base)
                tag = rng.choice(tags)
                idx = rng.randrange(base.count(f"<{tag}"))
                pos = -1
                for _ in range(idx + 1):
                    pos = base.index(f"<{tag}", pos + 1)
                end = base.index(">", pos) + 1
                if tag == "inertial":
                    end = base.index("</inertial>", pos) + len("</inertial>")
                text = base[:pos] + base[end:]
            elif cat == "unicode_number":  # one ASCII digit -> a digit of another script
                m = rng.choice([a for a in attrs if re.fullmatch(r"[-+0-9. ]+", a.group(2))])
                zero = rng.choice([0xFF10, 0x0660, 0x06F0, 0x0966, 0x1D7CE])
                val = re.sub(r"[0-9]", lambda d, z=zero: chr(z + int(d.group(0))), m.group(2),
                             count=1)
                text = base[:m.start(2)] + val + base[m.end(2):]
            elif cat == "whitespace":
                m = rng.choice([a for a in attrs if " " in a.group(2)])
                ws = rng.choice(["\t", "\n", "\r", "\u00a0", "&#9;", "&#10;", "  ", "\u2003",
                                 "\u3000", " \t"])
                text = base[:m.start(2)] + m.group(2).replace(" ", ws, 1) + base[m.end(2):]
            data = text if isinstance(text, bytes) else text.encode("utf-8")
            out[f"{cat}_{k:03d}"] = (cat, data)
    return out


_PIN = """
import sys, pinocchio as pin, numpy as np
xml = open(sys.argv[1], 'rb').read().decode('utf-8', 'replace')
m = pin.buildModelFromXML(xml)
d = m.createData(); q = pin.neutral(m)
M = pin.crba(m, d, q); M = np.triu(M) + np.triu(M, 1).T
ev = np.linalg.eigvalsh(M) if m.nv else np.array([])
bad = 'NONFINITE ' if not np.all(np.isfinite(M)) else ''
print(f"loaded {bad}nq={m.nq} nv={m.nv} mass={sum(y.mass for y in m.inertias):.3g} "
      f"min_eig_M={ev.min() if ev.size else float('nan'):.2g} "
      f"joints={[m.joints[j].shortname() for j in range(1, m.njoints)]}")
"""
_YOURDFPY = """
import sys, yourdfpy
u = yourdfpy.URDF.load(sys.argv[1], load_meshes=False, build_scene_graph=False)
print(f"loaded robot={u.robot.name[:40]!r} links={len(u.robot.links)} "
      f"joints={len(u.robot.joints)} valid={u.validate()}")
"""


def survey() -> None:
    tmp = Path(tempfile.mkdtemp())
    token = tmp / "secret.txt"
    token.write_text("TOKEN-4f1c\n")
    for f in sorted(HERE.glob("*.urdf")):
        data = f.read_bytes().replace(b"/etc/passwd", str(token).encode())
        g = tmp / f.name
        g.write_bytes(data)
        out = []
        for tool, code in (("pin", _PIN), ("yourdfpy", _YOURDFPY)):
            try:
                p = subprocess.run([sys.executable, "-c", code, str(g)], capture_output=True,
                                   text=True, timeout=60)
                if p.returncode < 0:
                    res = f"CRASH signal {-p.returncode}"
                elif p.returncode:
                    last = (p.stderr.strip().splitlines() or ["?"])[-1]
                    res = "raised " + last[:110]
                else:
                    res = p.stdout.strip()[:150]
                if "TOKEN-4f1c" in p.stdout + p.stderr:
                    res = "READ THE FILE: " + res
            except subprocess.TimeoutExpired:
                res = "HANG (> 60 s)"
            out.append(f"{tool}: {res}")
        print(f"{f.stem}\n    " + "\n    ".join(out), flush=True)


if __name__ == "__main__":
    survey() if "--survey" in sys.argv else write()
