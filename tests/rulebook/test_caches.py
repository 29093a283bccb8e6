"""Caches are owned and keyed by content: a Program's identity is what it says (equal programs built apart
are equal and hash alike), the non-negativity proofs are cached by that content in a bounded ProofCache,
and an encoder's memos are its own declared attributes, gone with it."""

from __future__ import annotations

import dataclasses
import gc
import weakref

import pytest

import rulebook
from rulebook import ir, nonneg
from rulebook.backends.z3_backend import Z3Encoder
from rulebook.backends.z3_real import AbstractEncoder, RealEncoder

# r >= 0 exactly when C >= 1: max(0, ego.v) - 1 [m/s] + C [m/s]
TEXT = "world {{ ego {{ v: float m/s }} }}\nrule r = max(0, ego.v) - 1 [m/s] + {c} [m/s]\n"


def _program(c: float = 1.5) -> ir.Program:
    return rulebook.loads(TEXT.format(c=c), verify=False, name="c.rb").program


def test_equal_programs_built_apart_are_equal_and_hash_alike():
    a, b = _program(), _program()
    assert a is not b and a == b and hash(a) == hash(b)
    assert a != _program(2.5)
    assert a._hash == hash(a)  # computed once, kept in the declared field
    moved = dataclasses.replace(a, source="elsewhere.rb")
    assert moved._hash is None and moved != a  # a rewritten program hashes its own content
    assert {a: 1}[b] == 1


def test_a_nodes_hash_is_a_declared_field_outside_equality_and_repr():
    t = ir.FloatT(None)
    x, y = ir.Const(t, 2.0), ir.Const(t, 2.0)
    hash(x)
    assert x._hash is not None and y._hash is None and x == y
    assert "_hash" in {f.name for f in dataclasses.fields(ir.Const)} and "_hash" not in repr(x)
    assert dataclasses.replace(x, value=3.0)._hash is None
    with pytest.raises(dataclasses.FrozenInstanceError):
        x._hash = 0  # type: ignore[misc]


def test_two_equal_programs_share_one_proof_and_different_ones_never_do():
    cache = nonneg.ProofCache()
    first = nonneg.prove_nonnegative(_program(1.5), cache)
    again = nonneg.prove_nonnegative(_program(1.5), cache)  # built apart: a hit, the same verdicts
    assert (cache.hits, cache.misses) == (1, 1) and again is first
    assert [r.status for r in first] == ["proved"]
    negative = nonneg.prove_nonnegative(_program(0.5), cache)
    assert [r.status for r in negative] == ["counterexample"] and (cache.hits, cache.misses) == (1, 2)


def test_programs_whose_hashes_collide_are_told_apart(monkeypatch):
    """Every node hashing to 0 (built after the patch): the two keys collide, and equality still tells them
    apart (the old lru_cache keyed a program through a tuple whose hash was always 0)."""
    monkeypatch.setattr(ir, "_cached_hash", lambda node: 0)
    good, bad = _program(1.5), _program(0.5)
    assert hash(nonneg.proof_key(good)) == hash(nonneg.proof_key(bad)) and good != bad
    cache = nonneg.ProofCache()
    assert [r.status for r in nonneg.prove_nonnegative(good, cache)] == ["proved"]
    assert [r.status for r in nonneg.prove_nonnegative(bad, cache)] == ["counterexample"]
    assert len(cache) == 2 and cache.hits == 0


def test_the_proof_cache_is_bounded_least_recently_used_first_out():
    cache = nonneg.ProofCache(size=2)
    for c in (1.5, 2.5, 1.5, 3.5):  # 1.5 used again before 3.5 comes: 2.5 goes
        nonneg.prove_nonnegative(_program(c), cache)
    assert len(cache) == 2 and (cache.hits, cache.misses) == (1, 3)
    nonneg.prove_nonnegative(_program(1.5), cache)
    nonneg.prove_nonnegative(_program(2.5), cache)
    assert (cache.hits, cache.misses) == (2, 4)


def test_load_uses_the_shared_proof_cache():
    text = TEXT.format(c=4.25)
    before = nonneg.PROOFS.misses
    rulebook.loads(text)
    hits = nonneg.PROOFS.hits
    rulebook.loads(text)
    assert nonneg.PROOFS.misses == before + 1 and nonneg.PROOFS.hits == hits + 1


@pytest.mark.parametrize("cls", [Z3Encoder, RealEncoder, AbstractEncoder])
def test_an_encoders_memos_are_declared_before_any_encoding(cls):
    enc = cls(_program(), {}, 1)
    names = {"_memo", "_memo_by_id", "_leaves_reals", "_defined_memo"}
    if cls is not Z3Encoder:
        names.add("_hazard_memo")
    assert names <= set(vars(enc)) and all(vars(enc)[n] == {} for n in names)


def _fresh_node(program: ir.Program) -> ir.Node:
    """A node only the caller holds: a quotient over the rule's body (it may leave the reals)."""
    body = program.rules[0].body
    return ir.Binary(body.ty, "div", body, ir.EgoField(body.ty, "v"))


@pytest.mark.parametrize("semantics", ["encode", "defined", "hazard"])
def test_a_memo_does_not_outlive_its_encoder(semantics):
    """The memos keep the nodes they saw (so that an id stays its own) for the encoder's life only; the
    static "can it leave the reals" memo lived on the Program before, and kept every node a proof saw."""
    program = _program()
    enc = RealEncoder(program, {}, 1)
    node = _fresh_node(program)
    getattr(enc, semantics)(node)
    ref = weakref.ref(node)
    del node
    gc.collect()
    assert ref() is not None  # held by the encoder's memo
    del enc
    gc.collect()
    assert ref() is None
    assert set(vars(program)) <= {f.name for f in dataclasses.fields(ir.Program)}  # nothing attached


def test_the_checkers_replay_shares_a_compiled_rulebook_between_equal_programs():
    from rulebook.check import replay

    a, b = _program(), _program()
    assert replay._book(a, {}) is replay._book(b, {})
    assert replay._book(_program(2.5), {}) is not replay._book(a, {})
