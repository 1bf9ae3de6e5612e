"""Analytic materials: physics (reciprocity, isotropy, energy, Fresnel, NDFs), registry, library."""

from __future__ import annotations

import numpy as np
import pytest

from core.coords import from_half_diff
from core.errors import ConfigError
from core.materials.models.albedo import directional_albedo
from core.materials.models.ashikhmin import AshikhminShirley
from core.materials.models.base import Material
from core.materials.models.fresnel import CONDUCTORS, make_fresnel, reflectance, schlick
from core.materials.models.lafortune import Lafortune
from core.materials.models.lambert import Lambert, OrenNayar
from core.materials.models.library import synthetic_materials
from core.materials.models.microfacet import GGX, Beckmann
from core.materials.models.mixture import Mixture
from core.materials.models.ndf import BeckmannDistribution, GGXDistribution, smith_g
from core.materials.models.registry import MODELS, make, parameters, parse_spec
from core.materials.models.ward import Ward
from core.tabulate import tabulate

THETAS = (0.0, 0.6, 1.2, 1.5)

# One or more representative instances of every model, at demanding parameters.
MATERIALS = {
    "lambert": Lambert(albedo=(0.9, 0.5, 0.1)),
    "oren-nayar": OrenNayar(albedo=0.8, sigma=0.5),
    "oren-nayar-fujii": OrenNayar(albedo=0.8, sigma=0.9, variant="fujii"),
    "ggx-plastic": GGX(roughness=0.15, ior=1.5, diffuse=(0.6, 0.2, 0.1)),
    "ggx-gold": GGX(roughness=0.05, fresnel="gold"),
    "ggx-separable-schlick": GGX(roughness=0.4, fresnel="schlick", f0=0.9, shadowing="separable"),
    "beckmann-copper": Beckmann(roughness=0.3, fresnel="copper"),
    "beckmann-coat": Beckmann(roughness=0.02, ior=1.6, diffuse=0.3, shadowing="separable"),
    "ward": Ward(diffuse=0.4, specular=0.3, alpha=0.1),
    "ward-original": Ward(diffuse=0.4, specular=0.3, alpha=0.1, variant="original"),
    "ashikhmin-shirley": AshikhminShirley(diffuse=0.6, specular=0.2, exponent=300),
    "lafortune-offspecular": Lafortune(diffuse=0.2, rho=0.6, cx=-1.0, cz=0.7, exponent=15),
    "lafortune-retro": Lafortune(diffuse=0.3, rho=0.5, cx=0.9, cz=0.9, exponent=8),
    "mixture": Mixture([(0.5, Lambert(albedo=0.7)), ((0.5, 0.3, 0.2), GGX(roughness=0.1))]),
}

# Those whose albedo the physics bounds by 1 (the qualitative Oren-Nayar and the original
# Ward are approximations known to overshoot; they are checked separately or not at all).
ENERGY_CONSERVING = [k for k in MATERIALS if k not in ("oren-nayar", "ward-original")]


def _upper(rng: np.random.Generator, n: int) -> np.ndarray:
    v = rng.normal(size=(n, 3))
    v[:, 2] = np.abs(v[:, 2]) + 1e-3
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def _rotate_z(v: np.ndarray, angle: np.ndarray) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.stack([c * v[:, 0] - s * v[:, 1], s * v[:, 0] + c * v[:, 1], v[:, 2]], axis=1)


@pytest.fixture(params=list(MATERIALS), ids=list(MATERIALS))
def material(request) -> Material:
    return MATERIALS[request.param]


def test_every_registered_model_is_exercised():
    assert {m.model for m in MATERIALS.values()} == set(MODELS)


# -- properties every model has ----------------------------------------------------------------


def test_reciprocity(material, rng):
    wi, wo = _upper(rng, 2000), _upper(rng, 2000)
    np.testing.assert_allclose(material.eval(wi, wo), material.eval(wo, wi), rtol=1e-11, atol=0)


def test_isotropy(material, rng):
    wi, wo = _upper(rng, 2000), _upper(rng, 2000)
    angle = rng.uniform(0.0, 2 * np.pi, 2000)
    np.testing.assert_allclose(
        material.eval(_rotate_z(wi, angle), _rotate_z(wo, angle)),
        material.eval(wi, wo),
        rtol=1e-9,
        atol=0,
    )


def test_finite_non_negative_and_zero_below_horizon(material, rng):
    wi, wo = _upper(rng, 2000), _upper(rng, 2000)
    f = material.eval(wi, wo)
    assert f.shape == (2000, 3)
    assert np.all(np.isfinite(f)) and np.all(f >= 0)
    below = wo * np.array([1.0, 1.0, -1.0])
    assert np.all(material.eval(wi, below) == 0)
    assert np.all(material.eval(below, wi) == 0)


def test_single_direction_pair_evaluates():
    f = GGX().eval(np.array([0.0, 0.0, 1.0]), np.array([0.6, 0.0, 0.8]))
    assert f.shape == (1, 3)


@pytest.mark.parametrize("key", ENERGY_CONSERVING)
def test_albedo_at_most_one(key):
    for theta in THETAS:
        a = directional_albedo(MATERIALS[key], theta)
        assert np.all(a <= 1.0 + 1e-9), (key, theta, a)
        assert np.all(a >= 0.0)


def test_params_round_trip_through_the_registry(material, rng):
    again = make(material.model, **material.params())
    wi, wo = _upper(rng, 500), _upper(rng, 500)
    np.testing.assert_array_equal(again.eval(wi, wo), material.eval(wi, wo))


# -- diffuse -----------------------------------------------------------------------------------


@pytest.mark.parametrize("theta", THETAS)
def test_lambert_albedo_is_rho(theta):
    a = directional_albedo(Lambert(albedo=(0.2, 0.5, 1.0)), theta)
    np.testing.assert_allclose(a, [0.2, 0.5, 1.0], rtol=1e-12)


@pytest.mark.parametrize("variant", ["qualitative", "fujii"])
def test_oren_nayar_without_roughness_is_lambert(variant, rng):
    wi, wo = _upper(rng, 500), _upper(rng, 500)
    on = OrenNayar(albedo=0.6, sigma=0.0, variant=variant)
    np.testing.assert_allclose(on.eval(wi, wo), Lambert(albedo=0.6).eval(wi, wo), rtol=1e-14)


def test_oren_nayar_energy():
    for sigma in (0.1, 0.3, 0.6, 1.0):
        fujii = OrenNayar(albedo=1.0, sigma=sigma, variant="fujii")
        qualitative = OrenNayar(albedo=1.0, sigma=sigma)
        for theta in THETAS:
            assert directional_albedo(fujii, theta)[0] <= 1.0 + 1e-12
            # The qualitative model's documented overshoot near grazing is under 1 %.
            assert directional_albedo(qualitative, theta)[0] <= 1.01
    # Roughness darkens at normal incidence (the flattening that makes the moon look flat).
    assert directional_albedo(OrenNayar(albedo=1.0, sigma=0.5), 0.0)[0] < 0.9


# -- Fresnel -----------------------------------------------------------------------------------


@pytest.mark.parametrize("n", [1.0, 1.33, 1.5, 2.4])
def test_dielectric_fresnel_limits(n):
    f = reflectance(np.array([1.0, 0.0, 1e-9]), n)
    np.testing.assert_allclose(f[0], ((n - 1) / (n + 1)) ** 2, rtol=1e-12)
    if n > 1:
        np.testing.assert_allclose(f[1:], 1.0, atol=1e-8)


def test_dielectric_fresnel_is_monotone_and_total_inside():
    c = np.linspace(0.0, 1.0, 201)
    f = reflectance(c, 1.5)[:, 0]
    assert np.all(np.diff(f) <= 1e-15)  # falls as the incidence gets steeper
    # From inside glass (relative index 1/1.5) beyond the critical angle: total reflection.
    critical = np.sqrt(1 - (1 / 1.5) ** 2)
    inside = reflectance(np.array([critical * 0.99, critical * 0.5]), 1 / 1.5)
    np.testing.assert_allclose(inside, 1.0, rtol=1e-12)


def test_conductor_fresnel_limits():
    eta, k = (np.array(v) for v in CONDUCTORS["gold"])
    f = reflectance(np.array([1.0, 0.0]), eta, k)
    np.testing.assert_allclose(f[0], ((eta - 1) ** 2 + k**2) / ((eta + 1) ** 2 + k**2), rtol=1e-12)
    np.testing.assert_allclose(f[1], 1.0, atol=1e-12)
    # Gold is yellow: red reflects more than blue at normal incidence.
    assert f[0, 0] > f[0, 1] > f[0, 2]


def test_schlick_limits_and_fresnel_kinds():
    np.testing.assert_allclose(schlick(np.array([1.0, 0.0]), 0.04), [[0.04] * 3, [1.0] * 3])
    cos = np.linspace(0, 1, 11)
    assert make_fresnel("none")(cos).tolist() == np.ones((11, 3)).tolist()
    np.testing.assert_allclose(make_fresnel("dielectric", ior=1.5)(cos), reflectance(cos, 1.5))
    np.testing.assert_allclose(make_fresnel("chrome")(cos), make_fresnel("chromium")(cos))
    with pytest.raises(ConfigError, match="eta and k"):
        make_fresnel("conductor")


# -- microfacet --------------------------------------------------------------------------------


@pytest.mark.parametrize("dist", [GGXDistribution, BeckmannDistribution])
@pytest.mark.parametrize("alpha", [0.005, 0.05, 0.3, 1.0])
def test_ndf_is_normalised(dist, alpha):
    # ∫ D(h) cos θh dω = 2π ∫ D cos θ sin θ dθ; θ = π/2·u⁴ resolves the narrowest peaks.
    x, w = np.polynomial.legendre.leggauss(128)
    u, wu = 0.5 * (x + 1), 0.5 * w
    theta = np.pi / 2 * u**4
    jac = np.pi / 2 * 4 * u**3
    d = dist(alpha).d(np.cos(theta))
    integral = 2 * np.pi * np.sum(wu * jac * d * np.cos(theta) * np.sin(theta))
    assert integral == pytest.approx(1.0, abs=1e-9)


@pytest.mark.parametrize("dist", [GGXDistribution, BeckmannDistribution])
def test_smith_shadowing_bounds(dist, rng):
    ci, co = rng.uniform(1e-3, 1.0, (2, 1000))
    d = dist(0.4)
    correlated = smith_g(d, ci, co)
    separable = smith_g(d, ci, co, form="separable")
    assert np.all((separable > 0) & (separable <= correlated) & (correlated <= 1))
    np.testing.assert_allclose(smith_g(dist(1e-3), np.array([1.0]), np.array([1.0])), 1.0)


@pytest.mark.parametrize("cls", [GGX, Beckmann])
@pytest.mark.parametrize("shadowing", ["correlated", "separable"])
def test_white_furnace(cls, shadowing):
    """With F = 1 a microfacet lobe reflects at most what arrives; a smooth one nearly all."""
    for alpha in (0.01, 0.1, 0.5, 1.0):
        m = cls(roughness=alpha, fresnel="none", shadowing=shadowing)
        for theta in THETAS:
            assert directional_albedo(m, theta)[0] <= 1.0 + 1e-9
    smooth = cls(roughness=0.01, fresnel="none", shadowing=shadowing)
    assert directional_albedo(smooth, 0.0)[0] == pytest.approx(1.0, abs=2e-4)
    # Single scattering loses energy as the surface roughens (no multiple bounces).
    rough = directional_albedo(cls(roughness=1.0, fresnel="none"), 0.0)[0]
    assert 0.2 < rough < directional_albedo(cls(roughness=0.3, fresnel="none"), 0.0)[0]


def test_smooth_dielectric_reflects_fresnel_at_normal_incidence():
    m = GGX(roughness=0.005, ior=1.5)
    assert directional_albedo(m, 0.0)[0] == pytest.approx(0.04, rel=1e-3)


def test_diffuse_base_is_fresnel_weighted_lambert(rng):
    wi, wo = _upper(rng, 300), _upper(rng, 300)
    coat = GGX(roughness=0.2, ior=1.5, diffuse=0.5)
    bare = GGX(roughness=0.2, ior=1.5)
    ti, to = 1 - reflectance(wi[:, 2], 1.5), 1 - reflectance(wo[:, 2], 1.5)
    np.testing.assert_allclose(coat.eval(wi, wo) - bare.eval(wi, wo), 0.5 / np.pi * ti * to)


def test_ggx_matches_closed_form_at_the_specular_peak():
    # At h = n: D = 1/(π α²); at normal incidence G2 = 1; F = ((n-1)/(n+1))².
    z = np.array([[0.0, 0.0, 1.0]])
    f = GGX(roughness=0.3, ior=1.5).eval(z, z)
    assert f[0, 0] == pytest.approx(0.04 / (np.pi * 0.09) / 4, rel=1e-12)


# -- Ward, Ashikhmin-Shirley, Lafortune, mixtures ----------------------------------------------


def test_normalised_ward_conserves_energy_at_any_width():
    for alpha in (0.01, 0.1, 0.4, 1.0):
        m = Ward(diffuse=0.0, specular=1.0, alpha=alpha)
        for theta in (*THETAS, 1.56):
            assert directional_albedo(m, theta)[0] <= 1.0 + 1e-9


def test_ashikhmin_shirley_energy():
    for exponent in (1, 10, 100, 10000):
        m = AshikhminShirley(diffuse=0.7, specular=0.3, exponent=exponent)
        for theta in THETAS:
            assert directional_albedo(m, theta)[0] <= 1.0
    assert directional_albedo(AshikhminShirley(diffuse=1.0, specular=0.0), 0.0)[0] < 1.0


@pytest.mark.parametrize("exponent", [1.0, 10.0, 100.0])
def test_lafortune_phong_lobe_reflects_rho_at_normal_incidence(exponent):
    m = Lafortune(diffuse=0.0, rho=0.7, cx=-1.0, cz=1.0, exponent=exponent)
    assert directional_albedo(m, 0.0)[0] == pytest.approx(0.7, rel=1e-6)


def test_lafortune_retro_lobe_peaks_towards_the_light():
    m = Lafortune(diffuse=0.0, rho=1.0, cx=1.0, cz=1.0, exponent=20)
    wi = np.array([[np.sin(1.0), 0.0, np.cos(1.0)]])
    mirror = wi * np.array([-1.0, -1.0, 1.0])
    assert m.eval(wi, wi)[0, 0] > 100 * m.eval(wi, mirror)[0, 0]


def test_mixture_is_the_weighted_sum(rng):
    a, b = Lambert(albedo=0.5), GGX(roughness=0.1, fresnel="silver")
    mix = Mixture([(0.3, a), ((0.7, 0.6, 0.5), b)])
    wi, wo = _upper(rng, 300), _upper(rng, 300)
    want = 0.3 * a.eval(wi, wo) + np.array([0.7, 0.6, 0.5]) * b.eval(wi, wo)
    np.testing.assert_allclose(mix.eval(wi, wo), want, rtol=1e-14)


# -- tabulation --------------------------------------------------------------------------------


@pytest.mark.parametrize("key", ["ggx-gold", "lafortune-retro", "mixture"])
def test_tabulation_is_nan_exactly_at_unreachable_bins_and_matches_eval(key, small_grid):
    m = MATERIALS[key]
    table = tabulate(m.eval, small_grid)
    reach = small_grid.reachable
    assert np.array_equal(np.isnan(table.values).any(axis=0), ~reach)
    assert np.array_equal(np.isnan(table.values).all(axis=0), ~reach)
    th, td, pd = small_grid.tabulation_points()
    wi, wo = from_half_diff(th[reach], td[reach], pd[reach])
    assert ((wi[:, 2] > 0) & (wo[:, 2] > 0)).all()  # never a value from below the horizon
    np.testing.assert_allclose(table.values[:, reach].T, m.eval(wi, wo), rtol=1e-12)


# -- registry ----------------------------------------------------------------------------------


def test_make_parses_strings():
    m = make("lambert", albedo="0.1,0.2,0.3", name="swatch")
    assert isinstance(m, Lambert) and m.name == "swatch"
    np.testing.assert_array_equal(m.albedo, [0.1, 0.2, 0.3])
    g = make("GGX", roughness="0.25", fresnel="gold")
    assert g.roughness == 0.25 and g.params()["fresnel"] == "conductor"
    assert make("oren_nayar", sigma="0.2").sigma == 0.2


@pytest.mark.parametrize(
    ("model", "params", "match"),
    [
        ("plaster", {}, r"unknown model 'plaster'; valid models: lambert, "),
        ("ggx", {"rough": "0.1"}, r"ggx: unknown parameter 'rough'; valid: roughness, "),
        ("ggx", {"roughness": "abc"}, r"ggx: roughness must be a number"),
        ("ggx", {"roughness": "5"}, r"ggx: roughness must be in"),
        ("lambert", {"albedo": "0.1,0.2"}, r"lambert: albedo must be a number or 3 numbers"),
        ("lambert", {"albedo": "1.5"}, r"lambert: albedo must lie in \[0, 1\]"),
        ("ward", {"variant": "new"}, r"ward: variant must be one of normalized, original"),
        ("mixture", {}, r"mixture: parameter 'components' is required"),
    ],
)
def test_make_refuses_with_one_line(model, params, match):
    with pytest.raises(ConfigError, match=match) as info:
        make(model, **params)
    assert "\n" not in str(info.value)


def test_parameters_lists_defaults():
    assert parameters("lambert") == {"albedo": 0.8}
    assert parameters("ggx")["roughness"] == 0.2
    assert parameters("mixture") == {"components": "required"}


def test_mixture_from_a_spec_string(rng):
    m = make("mixture", components="0.6*lambert(albedo=0.8,0.5,0.2) + 0.4*ggx(roughness=1e-1)")
    want = Mixture([(0.6, Lambert(albedo=(0.8, 0.5, 0.2))), (0.4, GGX(roughness=0.1))])
    wi, wo = _upper(rng, 200), _upper(rng, 200)
    np.testing.assert_allclose(m.eval(wi, wo), want.eval(wi, wo), rtol=1e-14)
    assert isinstance(parse_spec("lafortune"), Lafortune)
    with pytest.raises(ConfigError, match="unbalanced"):
        make("mixture", components="lambert(albedo=0.5")


# -- the synthetic library ---------------------------------------------------------------------


@pytest.fixture(scope="module")
def library() -> list[Material]:
    return synthetic_materials(120, seed=3)


def test_library_is_varied_named_and_deterministic(library):
    names = [m.name for m in library]
    assert len(library) == 120 and len(set(names)) == 120
    assert all(name and " " not in name for name in names)
    assert {m.model for m in library} == set(MODELS)
    again = synthetic_materials(120, seed=3)
    assert [m.name for m in again] == names
    assert [m.params() for m in again] == [m.params() for m in library]
    assert [m.name for m in synthetic_materials(100, seed=3)] == names[:100]
    assert [m.name for m in synthetic_materials(120, seed=4)] != names
    metals = {m.params().get("eta", None) and tuple(m.params()["eta"]) for m in library}
    assert len(metals - {None}) >= 5  # several measured conductors


def test_library_is_reciprocal_and_conserves_energy(library, rng):
    wi, wo = _upper(rng, 300), _upper(rng, 300)
    for m in library:
        np.testing.assert_allclose(m.eval(wi, wo), m.eval(wo, wi), rtol=1e-11, err_msg=m.name)
        for theta in (0.3, 1.3):
            a = directional_albedo(m, theta, n=48)
            assert np.all(a <= 1.0) and np.all(a > 0.0), (m.name, theta, a)
