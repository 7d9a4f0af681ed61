"""The committed params YAMLs and README tables are what the schemas generate; engine.yaml obeys them."""
import shutil

import pytest
import yaml

from ctamd_runtime import gen_params
from ctamd_runtime.schema import SHARED, params_file_section


def test_committed_yaml_and_readme_tables_match_the_schemas():
    stale = gen_params.stale()
    assert not stale, (f'generated files differ from their schemas: {[str(p) for p in stale]}; '
                       'edit the schema and run `python -m ctamd_runtime.gen_params`')


def test_a_hand_edit_is_caught(tmp_path):
    readmes = {p for p in gen_params.generated() if p.name == 'README.md'}
    for p in readmes:
        dst = tmp_path / p.relative_to(gen_params.SRC)
        dst.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(p, dst)
    assert gen_params.main(['--src', str(tmp_path)]) == 0
    assert gen_params.stale(tmp_path) == []
    sim_yaml = tmp_path / 'ctamd_sim' / 'config' / 'sim.yaml'
    sim_yaml.write_text(sim_yaml.read_text().replace('substeps: 4', 'substeps: 8'))
    readme = tmp_path / 'ctamd_bringup' / 'README.md'
    readme.write_text(readme.read_text().replace('| `depth` | int | `2000`', '| `depth` | int | `4000`'))
    assert set(gen_params.stale(tmp_path)) == {sim_yaml, readme}
    assert gen_params.main(['--check', '--src', str(tmp_path)]) == 1
    readme.write_text(readme.read_text().replace('<!-- params:recorder end -->', ''))
    with pytest.raises(ValueError, match='add the markers'):
        gen_params.generated(tmp_path)


def test_every_generated_yaml_resolves_to_the_defaults():
    for n in gen_params.NODES:
        schema = n.load()
        doc = yaml.safe_load((gen_params.SRC / n.package / n.yaml).read_text())
        assert schema.resolve(params_file_section(doc, n.node)) == schema.resolve(), n.node


def test_engine_yaml_sections_resolve_under_their_schemas():
    doc = yaml.safe_load((gen_params.SRC / gen_params.ENGINE_YAML).read_text())
    shared = SHARED.resolve(params_file_section(doc))          # /** holds suite-wide keys only
    assert shared['use_sim_time'] is True and shared['control_rate_hz'] == 20000.0
    assert shared['model.drive.topology'] == 'h_bridge'
    checked = 0
    for n in gen_params.NODES:
        n.load().resolve(params_file_section(doc, n.node))    # ConfigError names a bad key
        checked += n.node in doc
    assert checked >= 1
    # every section is a node's default name (a `sim_node` default silently ignored `sim:`)
    assert set(doc) - {'/**'} <= {n.node for n in gen_params.NODES}
