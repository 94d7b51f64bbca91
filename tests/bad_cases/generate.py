"""Generate tests/bad_cases/*.toml: the default case with one defect each (run once, files committed)."""
import copy, math, pathlib, tomllib, tomli_w
root = pathlib.Path(__file__).resolve().parents[2]
base_text = (root / 'cases/tall_building.toml').read_text()
base = tomllib.loads(base_text)
out = root / 'tests/bad_cases'
DEL = object()

def put(data, dotted, value):
    parts = dotted.split('.')
    node = data
    for p in parts[:-1]:
        node = node.setdefault(p, {})
    if value is DEL:
        del node[parts[-1]]
    else:
        node[parts[-1]] = value

cases = {
 # name: (changes, expected key, expected fragment)
 "negative_viscosity": ({"fluid.viscosity": -1.0}, "fluid.viscosity", "greater than 0"),
 "zero_fluid_density": ({"fluid.density": 0.0}, "fluid.density", "greater than 0"),
 "zero_young": ({"structure.young_modulus": 0.0}, "structure.young_modulus", "greater than 0"),
 "negative_structure_density": ({"structure.density": -160.0}, "structure.density", "greater than 0"),
 "poisson_half": ({"structure.poisson_ratio": 0.5}, "structure.poisson_ratio", "less than 0.5"),
 "poisson_negative": ({"structure.poisson_ratio": -0.2}, "structure.poisson_ratio", "greater than or equal to 0"),
 "epsilon_zero": ({"penalization.epsilon": 0.0}, "penalization.epsilon", "greater than 0"),
 "epsilon_string": ({"penalization.epsilon": "small"}, "penalization.epsilon", "valid number"),
 "tolerance_negative": ({"coupling.tolerance": -0.01}, "coupling.tolerance", "greater than 0"),
 "iterations_zero": ({"coupling.max_iterations": 0}, "coupling.max_iterations", "greater than or equal to 1"),
 "iterations_float": ({"coupling.max_iterations": 2.5}, "coupling.max_iterations", "valid integer"),
 "min_above_max": ({"coupling.min_iterations": 30}, "coupling", "min_iterations (30) is above max_iterations"),
 "unknown_method": ({"coupling.method": "newton"}, "coupling.method", "'none', 'constant', 'aitken' or 'iqn-ils'"),
 "relaxation_zero": ({"coupling.relaxation": 0.0}, "coupling.relaxation", "greater than 0"),
 "bounds_reversed": ({"coupling.relaxation_bounds": [1.5, 0.1]}, "coupling", "lower < upper"),
 "unknown_measure": ({"coupling.measure": "max"}, "coupling.measure", "'absolute', 'relative' or 'residual'"),
 "typo_top_level": ({"penalisation": {"epsilon": 1e-3}}, "penalisation", "did you mean 'penalization'"),
 "typo_fluid_key": ({"fluid.viscosty": 1.0}, "fluid.viscosty", "did you mean 'viscosity'"),
 "typo_structure_key": ({"structure.youngs_modulus": 1.0}, "structure.youngs_modulus", "did you mean 'young_modulus'"),
 "typo_coupling_key": ({"coupling.tolerence": 0.01}, "coupling.tolerence", "did you mean 'tolerance'"),
 "missing_fluid": ({"fluid": DEL}, "fluid", "required key is missing"),
 "missing_structure_E": ({"structure.young_modulus": DEL}, "structure.young_modulus", "required key is missing"),
 "missing_tolerance": ({"coupling.tolerance": DEL}, "coupling.tolerance", "required key is missing"),
 "missing_geometry_size": ({"geometry.fluid.size": DEL}, "geometry.fluid.size", "required key is missing"),
 "missing_boundary_side": ({"fluid.boundary.right": DEL}, "fluid.boundary", "missing: right"),
 "unknown_side": ({"fluid.boundary.front": {"type": "no_slip"}}, "fluid.boundary.front", "not a side of the fluid box"),
 "unknown_bc_type": ({"fluid.boundary.right": {"type": "periodic"}}, "fluid.boundary.right.type", "'velocity', 'no_slip' or 'outflow'"),
 "velocity_missing_y": ({"fluid.boundary.left": {"type": "velocity", "x": "1"}}, "fluid.boundary.left", "missing: y"),
 "no_slip_with_value": ({"fluid.boundary.bottom": {"type": "no_slip", "y": "1"}}, "fluid.boundary.bottom", "takes no x or y"),
 "formula_exec": ({"fluid.boundary.left.x": 'exec("rm -rf ~")'}, "fluid.boundary.left.x", "unknown function 'exec'"),
 "formula_system_call": ({"fluid.boundary.top.x": 'system("ls")'}, "fluid.boundary.top.x", "unknown function 'system'"),
 "formula_semicolon": ({"fluid.boundary.left.y": '0; exec("ls")'}, "fluid.boundary.left.y", "unknown function 'exec'"),
 "formula_string_literal": ({"fluid.boundary.left.x": '"100"'}, "fluid.boundary.left.x", "unexpected character '\"'"),
 "formula_unknown_name": ({"fluid.boundary.left.x": "100*(z/180)"}, "fluid.boundary.left.x", "unknown name 'z'"),
 "formula_freefem_comment": ({"coupling.initial_displacement.x": "0 // ;exec"}, "coupling.initial_displacement.x", "unexpected character"),
 "formula_unbalanced": ({"coupling.initial_displacement.y": "(y + 1"}, "coupling.initial_displacement.y", "expected ')'"),
 "formula_wrong_arity": ({"fluid.boundary.left.x": "pow(y)"}, "fluid.boundary.left.x", "takes 2 argument"),
 "formula_array": ({"fluid.boundary.left.x": [1, 2]}, "fluid.boundary.left.x", "expected a formula string"),
 "constant_bad_name": ({"constants": {"bad name": 1.0}}, "constants", "must be an identifier"),
 "constant_shadows_function": ({"constants": {"sin": 1.0}}, "constants", "must be an identifier other than"),
 "name_with_path": ({"case.name": "../../etc/passwd"}, "case.name", "must start with a letter"),
 "name_with_quote": ({"case.name": 'a"; exec("ls")'}, "case.name", "must start with a letter"),
 "structure_outside": ({"geometry.structure.origin": [740.0, 0.0]}, "geometry.structure", "not inside the fluid box"),
 "structure_below": ({"geometry.structure.origin": [180.0, -10.0]}, "geometry.structure", "not inside the fluid box"),
 "negative_size": ({"geometry.fluid.size": [-750.0, 540.0]}, "geometry.fluid.size.0", "greater than 0"),
 "zero_mesh_size": ({"geometry.fluid.mesh_size": 0.0}, "geometry.fluid.mesh_size", "greater than 0"),
 "mesh_size_too_big": ({"geometry.structure.mesh_size": 100.0}, "geometry.structure.mesh_size", "larger than the box"),
 "mesh_absurdly_fine": ({"geometry.fluid.mesh_size": 0.05}, "geometry.fluid.mesh_size", "--force"),
 "clamped_unknown_side": ({"geometry.structure.clamped": ["underneath"]}, "geometry.structure.clamped", "underneath is not a side"),
 "clamped_empty": ({"geometry.structure.clamped": []}, "geometry.structure.clamped", "at least one clamped side"),
 "clamped_twice": ({"geometry.structure.clamped": ["bottom", "bottom"]}, "geometry.structure.clamped", "listed twice"),
 "origin_three_numbers": ({"geometry.fluid.origin": [0.0, 0.0, 0.0]}, "geometry.fluid.origin", "at most 2 items"),
 "gravity_string": ({"gravity": "down"}, "gravity", "valid"),
 "weight_unknown": ({"effects.fluid_weight": "none"}, "effects.fluid_weight", "'off', 'body' or 'hydrostatic'"),
 "old_weight_key": ({"fluid.weight": "body"}, "fluid.weight", "unknown key"),
 "velocity_without_inflow": ({"effects.inflow": False}, "fluid.boundary.left", "set effects.inflow = true"),
 "fluid_weight_without_gravity": ({"effects.gravity": False}, "effects.fluid_weight", "needs effects.gravity = true"),
 "gravity_on_but_zero": ({"gravity": [0.0, 0.0]}, "gravity", "the gravity vector is zero"),
 "effects_typo": ({"effects.inflw": True}, "effects.inflw", "did you mean 'inflow'"),
 "probe_outside": ({"probes": {"tip": {"point": [900.0, 10.0], "field": "velocity"}}}, "probes.tip.point", "outside the fluid box"),
 "probe_displacement_outside": ({"probes": {"tip": {"point": [100.0, 10.0], "field": "displacement"}}}, "probes.tip.point", "outside the structure"),
 "probe_bad_field": ({"probes": {"tip": {"point": [10.0, 10.0], "field": "vorticity"}}}, "probes.tip.field", "'displacement', 'velocity' or 'pressure'"),
 "probe_bad_name": ({"probes": {"tip top": {"point": [10.0, 10.0], "field": "pressure"}}}, "probes", "probe name"),
 "rigid_moving": ({"structure.rigid": True, "coupling.initial_displacement.x": "1"}, "coupling.initial_displacement", "does not move"),
 "roller_and_clamp": ({"geometry.structure.rollers": ["bottom"]}, "geometry.structure.rollers", "clamped already"),
 "hole_outside": ({"geometry.holes": [{"name": "c", "center": [745.0, 300.0], "radius": 10.0, "mesh_size": 2.0}]}, "geometry.holes.0", "strictly inside the fluid box"),
 "hole_on_structure": ({"geometry.holes": [{"name": "c", "center": [195.0, 100.0], "radius": 10.0, "mesh_size": 2.0}]}, "geometry.holes.0", "overlaps the structure"),
 "hole_bad_name": ({"geometry.holes": [{"name": "c d", "center": [500.0, 300.0], "radius": 10.0, "mesh_size": 2.0}]}, "geometry.holes.0.name", "must start with a letter"),
 "hole_shape_unknown": ({"geometry.holes": [{"name": "c", "shape": "star", "center": [500.0, 300.0], "radius": 10.0, "mesh_size": 2.0}]}, "geometry.holes.0.shape", "'circle'"),
 "holes_overlap": ({"geometry.holes": [{"name": "a", "center": [500.0, 300.0], "radius": 10.0, "mesh_size": 2.0}, {"name": "b", "center": [505.0, 300.0], "radius": 10.0, "mesh_size": 2.0}]}, "geometry.holes.1", "overlaps hole 'a'"),
 "band_touches_box": ({"geometry.fluid.refinement": {"margin": 5.0, "mesh_size": 2.0}}, "geometry.fluid.refinement.margin", "strictly inside the fluid box"),
 "circle_without_radius": ({"geometry.structure": {"shape": "circle", "center": [195.0, 100.0], "mesh_size": 2.0}}, "geometry.structure", "needs center and radius"),
 "elastic_circle": ({"geometry.structure": {"shape": "circle", "center": [195.0, 100.0], "radius": 10.0, "mesh_size": 2.0, "clamped": ["bottom"]}}, "geometry.structure", "make it rigid"),
 "newton_tolerance_zero": ({"fluid.newton_tolerance": 0.0}, "fluid.newton_tolerance", "greater than 0"),
 "fluid_element_p3": ({"fluid.element": "P3"}, "fluid.element", "'P1b' or 'P2'"),
 "alpha_one": ({"effects.penalty_law": "power", "penalization.alpha": 1.0}, "penalization.alpha", "greater than 1"),
 "alpha_above_two": ({"penalization.alpha": 2.5}, "penalization.alpha", "less than or equal to 2"),
 "power_law_alpha_two": ({"effects.penalty_law": "power"}, "penalization.alpha", "needs 1 < alpha < 2"),
 "penalty_law_unknown": ({"effects.penalty_law": "cubic"}, "effects.penalty_law", "'linear' or 'power'"),
 "indicator_unknown": ({"effects.indicator": "smooth"}, "effects.indicator", "'p0', 'quadrature', 'regularized' or 'conforming'"),
 "regularization_negative": ({"penalization.regularization": -1.0}, "penalization.regularization", "greater than 0"),
 "transport_unknown": ({"effects.transport": "large"}, "effects.transport", "'small' or 'full'"),
 "polygon_crossing": ({"geometry.holes": [{"name": "z", "shape": "polygon", "points": [[400, 100], [500, 100], [400, 200], [520, 160]], "mesh_size": 5.0}]}, "geometry.holes.0", "crosses itself"),
 "polygon_two_points": ({"geometry.structure": {"shape": "polygon", "points": [[180, 0], [210, 0]], "mesh_size": 5.0}}, "geometry.structure.points", "at least 3 points"),
 "polygon_edge_unknown": ({"geometry.structure": {"shape": "polygon", "points": [[180, 0], [210, 0], [195, 180]], "mesh_size": 5.0, "clamped": ["base"]}}, "geometry.structure.clamped", "base is not an edge of the polygon"),
 "polygon_hole_with_radius": ({"geometry.holes": [{"name": "p", "shape": "polygon", "radius": 3.0, "points": [[400, 100], [500, 100], [450, 200]], "mesh_size": 5.0}]}, "geometry.holes.0", "takes points (no center or radius)"),
 "structure_without_geometry": ({"geometry.structure": DEL}, "", "needs both [structure] and [geometry.structure]"),
 "element_p3": ({"structure.element": "P3"}, "structure.element", "'P1' or 'P2'"),
 "solver_unknown": ({"run.solver": "cholmod"}, "run.solver", "'mumps' or 'umfpack'"),
 "timeout_zero": ({"run.step_timeout": 0}, "run.step_timeout", "greater than 0"),
 "output_folder_empty": ({"output.folder": ""}, "output.folder", "at least 1 character"),
}

# hostile and careless inputs (issue: injection, type confusion, numbers, geometry that fails in FreeFEM)
HOLE = {"name": "cyl", "shape": "circle", "center": [500.0, 300.0], "radius": 30.0, "mesh_size": 10.0}
cases.update({
 "name_trailing_newline": ({"case.name": "tall\n"}, "case.name", "must start with a letter"),
 "hole_name_trailing_newline": ({"geometry.holes": [dict(HOLE, name="cyl\n")]}, "geometry.holes.0.name", "must start with a letter"),
 "probe_name_trailing_newline": ({"probes": {"tip\n": {"point": [100.0, 300.0], "field": "pressure"}}}, "probes", "probe name"),
 "title_with_carriage_return": ({"case.title": 'wind\rexec("touch /tmp/x");//'}, "case.title", "control characters"),
 "title_huge": ({"case.title": "t" * 5000}, "case.title", "longer than 200"),
 "viscosity_true": ({"fluid.viscosity": True}, "fluid.viscosity", "valid number"),
 "gravity_booleans": ({"gravity": [True, False]}, "gravity.0", "valid number"),
 "max_iterations_true": ({"coupling.max_iterations": True}, "coupling.max_iterations", "valid integer"),
 "epsilon_numeric_string": ({"penalization.epsilon": "1e-3"}, "penalization.epsilon", "valid number"),
 "inflow_yes": ({"effects.inflow": "yes"}, "effects.inflow", "valid boolean"),
 "pictures_one": ({"output.pictures": 1}, "output.pictures", "valid boolean"),
 "picture_format_jpeg": ({"output.picture_format": "jpeg"}, "output.picture_format", "'png', 'pdf' or 'svg'"),
 "dpi_float": ({"output.dpi": 300.0}, "output.dpi", "valid integer"),
 "dpi_tiny": ({"output.dpi": 10}, "output.dpi", "greater than or equal to 50"),
 "size_1e200": ({"geometry.fluid.size": [1e200, 540.0]}, "geometry.fluid.size.0", "less than or equal to 1e+12"),
 "mesh_size_1e-200": ({"geometry.fluid.mesh_size": 1e-200}, "geometry.fluid.mesh_size", "greater than or equal to 1e-15"),
 "integer_10_400": ({"fluid.density": 10**400}, "fluid.density", "valid number"),
 "density_1e308": ({"structure.density": 1e308}, "structure.density", "less than or equal to 1e+12"),
 "young_1e308": ({"structure.young_modulus": 1e308}, "structure.young_modulus", "less than or equal to 1e+12"),
 "epsilon_denormal": ({"penalization.epsilon": 1e-320}, "penalization.epsilon", "greater than or equal to 1e-15"),
 "step_timeout_1e300": ({"run.step_timeout": 1e300}, "run.step_timeout", "less than or equal to 1e+06"),
 "folder_nul": ({"output.folder": "runs/a\x00b"}, "output.folder", "control characters"),
 "folder_300_chars": ({"output.folder": "r" * 300}, "output.folder", "longer than 255 bytes"),
 # a case file may not name another folder, which --force would clear (issue #19)
 "folder_absolute": ({"output.folder": "/tmp/someone-elses-run"}, "output.folder", "must be a relative path"),
 "folder_dot_dot": ({"output.folder": "../../x"}, "output.folder", "must not hold a '..' component"),
 "folder_dot_dot_inside": ({"output.folder": "runs/../../x"}, "output.folder", "must not hold a '..' component"),
 "formula_700_parentheses": ({"fluid.boundary.left.x": "(" * 700 + "y" + ")" * 700}, "fluid.boundary.left.x", "nested more than"),
 "formula_power_tower": ({"fluid.boundary.left.x": "y" + "^y" * 999}, "fluid.boundary.left.x", "invalid formula"),
 "formula_999_terms": ({"fluid.boundary.left.x": "+".join(["y"] * 999)}, "fluid.boundary.left.x", "more than 400 operations"),
 "formula_1e999": ({"fluid.boundary.left.x": "1e999 * y"}, "fluid.boundary.left.x", "not a finite number"),
 "formula_zero_over_zero": ({"fluid.boundary.left.x": "0/0"}, "fluid.boundary.left.x", "is not finite"),
 "formula_sqrt_negative": ({"fluid.boundary.left.x": "sqrt(-1 - y)"}, "fluid.boundary.left.x", "is not finite"),
 "formula_log_zero": ({"fluid.boundary.left.x": "log(y)"}, "fluid.boundary.left.x", "is not finite"),
 "formula_overflow": ({"fluid.boundary.top.x": "1e11 * 1e11 * y"}, "fluid.boundary.top.x", "is not finite"),
 "initial_displacement_1e300": ({"coupling.initial_displacement.x": "1e9 * y"}, "coupling.initial_displacement.x", "the structure would leave D"),
 "polygon_repeated_point": ({"geometry.holes": [{"name": "p", "shape": "polygon", "mesh_size": 10.0,
     "points": [[400.0, 100.0], [500.0, 100.0], [500.0, 100.0], [450.0, 200.0]]}]}, "geometry.holes.0", "repeats the next point"),
 "polygon_doubling_back": ({"geometry.holes": [{"name": "p", "shape": "polygon", "mesh_size": 10.0,
     "points": [[400.0, 100.0], [500.0, 100.0], [450.0, 100.0], [450.0, 200.0]]}]}, "geometry.holes.0", "double back"),
 "polygon_self_touching": ({"geometry.holes": [{"name": "p", "shape": "polygon", "mesh_size": 10.0,
     "points": [[400.0, 100.0], [500.0, 100.0], [500.0, 200.0], [450.0, 100.0], [400.0, 200.0]]}]}, "geometry.holes.0", "touches itself"),
 "hole_radius_1e-9": ({"geometry.holes": [dict(HOLE, radius=1e-9, mesh_size=1e-10)]}, "geometry.holes.0.radius", "smaller than"),
 "hole_mesh_size_tiny": ({"geometry.holes": [dict(HOLE, mesh_size=1e-6)]}, "geometry.holes.0.mesh_size", "boundary segments"),
 "band_mesh_size_tiny": ({"geometry.structure.origin": [180.0, 100.0], "geometry.fluid.refinement": {"margin": 20.0, "mesh_size": 1e-6}}, "geometry.fluid.refinement.mesh_size", "boundary segments"),
 "hole_named_structure": ({"geometry.holes": [dict(HOLE, name="structure")]}, "geometry.holes.0.name", "reserved"),
 "probe_columns_collide": ({"probes": {"tip": {"point": [100.0, 300.0], "field": "velocity"},
                                       "tip_x": {"point": [100.0, 200.0], "field": "pressure"}}}, "probes.tip_x", "also a column of probe 'tip'"),
 "constant_huge_integer": ({"constants": {"big": 10**400}}, "constants.big", "valid number"),
 # a key is user text too: in an error it is escaped, the error stays one line
 "boundary_key_carriage_return": ({"fluid.boundary": {**base["fluid"]["boundary"], "le\rft\nexec": {"type": "no_slip"}}},
                                  "", "le\\rft\\nexec: not a side of the fluid box"),
})
# only the files made here: hand-written cases (the gmsh ones) stay
for name in list(cases) + ['toml_syntax', 'empty_file', 'binary_garbage', 'deep_arrays']:
    (out / f'{name}.toml').unlink(missing_ok=True)
for name, (changes, key, fragment) in cases.items():
    data = copy.deepcopy(base)
    for k, v in changes.items():
        put(data, k, v)
    header = f"# bad case: {name}\n# expect-key: {key}\n# expect-message: {fragment}\n"
    (out / f"{name}.toml").write_text(header + tomli_w.dumps(data))
# two defects that are not dictionaries
(out / "toml_syntax.toml").write_text("# bad case: toml_syntax\n# expect-key: \n# expect-message: TOML syntax error\n[fluid]\nviscosity = = 1\n")
(out / "empty_file.toml").write_text("# bad case: empty_file\n# expect-key: case\n# expect-message: required key is missing\n")
(out / "binary_garbage.toml").write_bytes(b"# bad case: binary_garbage\n# expect-key: \n# expect-message: cannot read case file\n\xff\xfe\x00garbage")
(out / "deep_arrays.toml").write_text("# bad case: deep_arrays\n# expect-key: \n# expect-message: nested too deeply\n" + base_text + "\n[extra]\nv = " + "[" * 3000 + "]" * 3000 + "\n")

# issue 19: meshes that do not cover their region once, numbers out of bounds, hostile keys
POLYGON = [[500 + 100 * math.cos(2 * math.pi * k / 10_000), 300 + 100 * math.sin(2 * math.pi * k / 10_000)]
           for k in range(10_000)]
POLYGON[8000], POLYGON[9900] = POLYGON[9900], POLYGON[8000]  # one crossing, late among 10 000 edges
late = {
 "poisson_near_half": ({"structure.poisson_ratio": 0.4999999999999}, "structure.poisson_ratio", "too close to 0.5"),
 "structure_covers_inflow": ({"geometry.structure.origin": [0.0, 0.0]}, "geometry.structure",
                             "comes within one fluid mesh size (7.43) of the left boundary"),
 "structure_fills_box": ({"geometry.structure.origin": [0.0, 0.0], "geometry.structure.size": [750.0, 540.0]},
                         "geometry.structure", "reaches from the left side of the fluid box to within one fluid mesh size (7.43) of the right side"),
 "structure_spans_height": ({"geometry.structure.size": [30.0, 540.0]}, "geometry.structure",
                            "reaches from the bottom side of the fluid box to within one fluid mesh size (7.43) of the top side"),
 "polygon_10000_points_crossing": ({"geometry.holes": [{"name": "p", "shape": "polygon", "mesh_size": 10.0,
                                                        "points": POLYGON}]}, "geometry.holes.0", "crosses itself"),
 "key_100kb": ({"fluid.boundary": {**base["fluid"]["boundary"], "k" * 100_000: {"type": "no_slip"}}},
               "", "kkk...kkk"),  # the key cut in its middle, to a bounded line
 "key_homoglyph": ({"fluid.boundary": {**{k: v for k, v in base["fluid"]["boundary"].items() if k != "left"},
                                       "l\u0435ft": base["fluid"]["boundary"]["left"]}},
                   "fluid.boundary.l\\u0435ft", "not a side of the fluid box (did you mean 'left'?)"),
}
for name, (changes, key, fragment) in late.items():
    data = copy.deepcopy(base)
    for k, v in changes.items():
        put(data, k, v)
    (out / f"{name}.toml").write_text(f"# bad case: {name}\n# expect-key: {key}\n# expect-message: {fragment}\n"
                                      + tomli_w.dumps(data))


def gmsh22(nodes, lines, triangles, names=("walls", "outlet", "inlet"), numbers=None):
    """gmsh 2.2 text: nodes (x, y), lines (tag, a, b) and triangles (a, b, c) by node number."""
    numbers = numbers or range(1, len(nodes) + 1)
    groups = [f'1 {t} "{n}"' for t, n in enumerate(names, 1)] + [f'2 {len(names) + 1} "domain"']
    elements = [f"1 2 {t} {t} {a} {b}" for t, a, b in lines] + [f"2 2 {len(names) + 1} 1 {a} {b} {c}" for a, b, c in triangles]
    return "\n".join(["$MeshFormat", "2.2 0 8", "$EndMeshFormat", "$PhysicalNames", str(len(groups)), *groups,
                      "$EndPhysicalNames", "$Nodes", str(len(nodes)), *(f"{i} {x!r} {y!r} 0" for i, (x, y) in zip(numbers, nodes)),
                      "$EndNodes", "$Elements", str(len(elements)),
                      *(f"{i} {e}" for i, e in enumerate(elements, 1)), "$EndElements", ""])


def channel(nx=12, ny=2, length=6.0):
    """A structured channel [0, length] x [0, 1]: nodes, its boundary lines (1 walls, 2 outlet, 3 inlet), triangles."""
    node = lambda i, j: j * (nx + 1) + i + 1  # noqa: E731
    nodes = [(length * i / nx, j / ny) for j in range(ny + 1) for i in range(nx + 1)]
    lines = ([(1, node(i, 0), node(i + 1, 0)) for i in range(nx)] + [(2, node(nx, j), node(nx, j + 1)) for j in range(ny)]
             + [(1, node(i + 1, ny), node(i, ny)) for i in range(nx)] + [(3, node(0, j + 1), node(0, j)) for j in range(ny)])
    triangles = [t for j in range(ny) for i in range(nx)
                 for t in ((node(i, j), node(i + 1, j), node(i + 1, j + 1)), (node(i, j), node(i + 1, j + 1), node(i, j + 1)))]
    return nodes, lines, triangles, node


# the unit square in gmsh 4.1, its triangle block claiming 1e8 elements: meshio allocated 800 MB
SQUARE_41_BLOCK = """$MeshFormat
4.1 0 8
$EndMeshFormat
$PhysicalNames
4
1 1 "walls"
1 2 "outlet"
1 3 "inlet"
2 4 "domain"
$EndPhysicalNames
$Entities
0 4 1 0
1 0 0 0 1 0 0 1 1 0
2 1 0 0 1 1 0 1 2 0
3 0 1 0 1 1 0 1 1 0
4 0 0 0 0 1 0 1 3 0
1 0 0 0 1 1 0 1 4 4 1 2 3 4
$EndEntities
$Nodes
1 4 1 4
2 1 0 4
1
2
3
4
0 0 0
1 0 0
1 1 0
0 1 0
$EndNodes
$Elements
5 6 1 6
1 1 1 1
1 1 2
1 2 1 1
2 2 3
1 3 1 1
3 3 4
1 4 1 1
4 4 1
2 1 2 100000000
5 1 2 3
6 1 3 4
$EndElements
"""
nodes, lines, triangles, node = channel()
folded = list(nodes)
folded[node(6, 1) - 1] = (3.8, 0.5)  # an inner node dragged past its neighbour at x = 3.5
island = nodes + [(1.1, 0.2), (1.4, 0.2), (1.4, 0.4)]
k = len(nodes)
meshes = {
 "edge_without_line": (gmsh22(nodes, [l for l in lines if l != (1, node(7, 2), node(6, 2))], triangles),
                       "1 boundary edge(s) carry no boundary line"),
 "inlet_on_interior_edges": (gmsh22(nodes, [(1 if t == 3 else t, a, b) for t, a, b in lines]
                                    + [(3, node(6, j + 1), node(6, j)) for j in range(2)], triangles),
                             "boundary line(s) of 'inlet' lie inside the mesh"),
 "folded_triangles": (gmsh22(folded, lines, triangles), "both their triangles on one side (folded or overlapping"),
 "overlapping_triangles": (gmsh22(island, lines + [(1, k + 1, k + 2), (1, k + 2, k + 3), (1, k + 3, k + 1)],
                                  triangles + [(k + 1, k + 2, k + 3)]), "triangles overlap"),
 "element_block_1e8": (SQUARE_41_BLOCK, "an element block announces 100,000,000 elements"),
 "node_number_1e9": (gmsh22([(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)],
                            [(1, 1, 2), (2, 2, 3), (1, 3, 10**9), (3, 10**9, 1)], [(1, 2, 3), (1, 3, 10**9)],
                            numbers=[1, 2, 3, 10**9]), "node number 1,000,000,000 is out of range"),
}
channel_case = {"case": {"name": "gmsh_channel"}, "effects": {"inflow": True}, "geometry": {"fluid": {"mesh_file": ""}},
                "fluid": {"viscosity": 1.0, "density": 1.0, "boundary": {
                    "inlet": {"type": "velocity", "x": "4*y*(1 - y)", "y": "0"},
                    "outlet": {"type": "outflow"}, "walls": {"type": "no_slip"}}}}
for name, (text, fragment) in meshes.items():
    (out / "meshes" / f"{name}.msh").write_text(text)
    data = copy.deepcopy(channel_case)
    data["case"]["name"] = f"gmsh_{name}"
    data["geometry"]["fluid"]["mesh_file"] = f"meshes/{name}.msh"
    (out / f"gmsh_{name}.toml").write_text(f"# bad case: gmsh_{name}\n# expect-key: geometry.fluid.mesh_file\n"
                                           f"# expect-message: {fragment}\n" + tomli_w.dumps(data))
print(len(list(out.glob('*.toml'))), "bad cases")
