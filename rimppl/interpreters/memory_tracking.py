"""The particle memory an SMC run re-indexes at resampling: every particle tensor that has
passed a site, tracked by the memory it occupies rather than by the Python object.

Two tensors can share memory without one being the other: views (``x[:, 0]``, ``x.view``),
aliases that are not views (``x.detach()``, ``x.data``), expanded tensors. Re-indexing each
object would move shared memory twice (``x[anc][anc]``). So the unit of re-indexing is a
*region*: the rows ``[c + i*s0, c + i*s0 + width)``, i < N, of one storage, where s0 is the
particle stride. A tensor joins the region whose rows hold its rows; a new region takes the
full rows of the tensor's base, so that a slice passed through a site (``s[:, 0]`` of an
(N, D) state ``s``) moves the whole state row with it. A tensor whose dim 0 has stride 0
(expanded) is the same for every particle and is left alone, as are the run's inputs (the
same within a problem), the constants the interpreter declares (the machine's parameters and
buffers), leaf tensors that require grad (parameters) and tensors sharing their memory; a
site *value* on the memory of a parameter or weight is copied first (:meth:`ParticleMemory.
foreign`): a handler may hand back such a tensor as particle state. Regions hold their tensors
by weak reference: memory the program dropped is forgotten, so nothing grows with the run's
length.

>>> import torch
>>> mem = ParticleMemory(4)
>>> x = torch.arange(8.0).view(4, 2)
>>> for t in (x, x.detach(), x[:, 1]):   # one region: the memory of x
...     mem.track(t)
True
True
True
>>> len(mem.regions)
1
>>> mem.reindex(torch.tensor([3, 3, 0, 1]))
>>> x[:, 0].tolist()
[6.0, 6.0, 0.0, 2.0]
"""

from __future__ import annotations

import weakref

import torch


class Region:
    """Rows [c + i*s0, c + i*s0 + width) of one storage, in elements of ``itemsize`` bytes."""

    __slots__ = (
        "ptr",
        "c",
        "s0",
        "width",
        "itemsize",
        "geometry",
        "members",
        "dense",
        "__weakref__",
    )

    def __init__(self, ptr: int, c: int, s0: int, width: int, itemsize: int, geometry=None):
        self.ptr, self.c, self.s0, self.width, self.itemsize = ptr, c, s0, width, itemsize
        # None for row blocks; (offset, shape, strides) for a tensor whose rows interleave
        # (a transpose): no row view describes it, so only exact aliases share its region.
        self.geometry = geometry
        self.members: dict[int, weakref.ref] = {}
        # id of a member whose memory is exactly the region: index it directly.
        self.dense: int | None = None

    def holds(self, t: torch.Tensor, off: int, s0: int, extent: int, itemsize: int) -> bool:
        """Whether a tensor's row i lies in this region's row i, for every i."""
        if itemsize != self.itemsize:
            return False
        if self.geometry is not None:
            return self.geometry == (off, t.shape, t.stride())
        return s0 == self.s0 and 0 <= off - self.c and off - self.c + extent < self.width

    def overlaps(self, n: int, off: int, s0: int, extent: int, itemsize: int) -> bool:
        lo, hi = self.c * self.itemsize, (self.c + (n - 1) * self.s0 + self.width) * self.itemsize
        t_lo, t_hi = off * itemsize, (off + (n - 1) * s0 + extent + 1) * itemsize
        return t_lo < hi and lo < t_hi

    def view(self, n: int) -> torch.Tensor | None:
        """A live member, or an (N, width) view of the region through one; None if all died."""
        if self.dense is not None:
            ref = self.members.get(self.dense)
            t = ref() if ref is not None else None
            if t is not None:
                return t
        for ref in list(self.members.values()):
            t = ref()
            if t is not None:
                if self.geometry is not None:
                    return t  # an exact alias of the region
                return torch.as_strided(t, (n, self.width), (self.s0, 1), self.c)
        return None


class ParticleMemory:
    """Tracks particle tensors (dim 0 = N particle rows) by region; re-indexes them in place."""

    def __init__(self, n: int):
        self.n = n
        self.regions: dict[int, Region] = {}  # id(region) -> region, in creation order
        self.by_ptr: dict[int, list[Region]] = {}
        # The common case without the region machinery: a tensor that owns its memory alone
        # (contiguous, offset 0, no view or alias seen yet), by storage pointer.
        self.plain: dict[int, weakref.ref] = {}
        self.seen: dict[int, Region | int | None] = {}  # id -> region, plain ptr, None: constant
        self.constant_ptrs: set[int] = set()
        self.weight_ptrs: set[int] = set()  # the constants that are weights, not inputs

    def constant(self, t: torch.Tensor, weight: bool = False) -> None:
        """An input (the same for all particles of a problem) or, with ``weight``, a weight
        of the handlers: never re-indexed."""
        self.seen[id(t)] = None
        if t._base is not None:  # its views' base: views of the input skip straight away
            self.seen[id(t._base)] = None
        if t.numel():
            ptr = t.untyped_storage().data_ptr()
            self.constant_ptrs.add(ptr)
            if weight:
                self.weight_ptrs.add(ptr)

    def foreign(self, t: torch.Tensor) -> bool:
        """Whether ``t`` has N rows in memory that is no particle's: a leaf that requires grad
        (a parameter) or a declared weight. :meth:`track` leaves such memory alone, so a site
        *value* on it must be copied to be particle state (a handler that returns
        ``z.requires_grad_()``, or its own (N, ...) buffer, would otherwise never resample)."""
        if not t.shape or t.shape[0] != self.n:
            return False
        root = t if t._base is None else t._base
        if root.requires_grad and root.is_leaf:
            return True
        return (
            bool(self.weight_ptrs)
            and bool(t.numel())
            and (t.untyped_storage().data_ptr() in self.weight_ptrs)
        )
        # Constants live for the whole run (the interpreter holds the inputs): no weakref.

    def track(self, t: torch.Tensor) -> bool:
        """Start re-indexing ``t`` (and whatever shares its memory) at every resampling.

        False when ``t`` shares memory with another particle tensor in a layout whose rows
        do not line up with its own (the caller clones a value, or refuses an argument).
        """
        key = id(t)
        seen = self.seen
        if key in seen:
            return True
        n, shape = self.n, t.shape
        if not shape or shape[0] != n:
            return True  # not particle-batched
        base = t._base
        root = t if base is None else base
        if root.requires_grad and root.is_leaf:
            # A parameter (or a view of one) that merely has N rows: tensors a run makes are
            # never leaves that require grad, so this one came from outside the run.
            return True
        if base is None and t.is_contiguous() and t.storage_offset() == 0:
            ptr = t.data_ptr()
            if ptr and ptr not in self.plain and ptr not in self.by_ptr:
                if ptr in self.constant_ptrs:
                    return True
                self.plain[ptr] = weakref.ref(t, lambda _, key=key: self._forget(key))
                seen[key] = ptr
                return True
        if base is not None and id(base) in self.seen:
            return True  # a view of a tracked or constant tensor: its base's region holds it
        s0 = t.stride(0)
        if s0 == 0 or t.numel() == 0:
            return True  # expanded along the particles (the same for all of them), or empty
        storage = t.untyped_storage()
        ptr = storage.data_ptr()
        if ptr in self.constant_ptrs:
            return True
        if ptr in self.plain:
            self._upgrade(ptr)
        off, itemsize = t.storage_offset(), t.element_size()
        contiguous = t.is_contiguous()
        if contiguous:
            extent = s0 - 1  # the rows tile the memory
        else:
            extent = sum(
                (size - 1) * st for size, st in zip(shape[1:], t.stride()[1:], strict=True)
            )
        regions = self.by_ptr.get(ptr)
        if regions:
            for region in regions:
                if region.holds(t, off, s0, extent, itemsize):
                    self._join(region, t)
                    return True
            if any(r.overlaps(n, off, s0, extent, itemsize) for r in regions):
                return False
        if extent < s0:
            # Full rows of the base's grid: a slice moves the whole row it was cut from.
            c = off
            if base is not None or off:
                origin = 0 if base is None else base.storage_offset() * base.element_size()
                origin //= itemsize
                c = origin + (off - origin) // s0 * s0
                if c + n * s0 > storage.nbytes() // itemsize:
                    c = off
            region = Region(ptr, c, s0, s0, itemsize)
            if contiguous and c == off:
                region.dense = key
        else:
            if regions:
                return False
            region = Region(ptr, off, s0, extent + 1, itemsize, (off, shape, t.stride()))
            region.dense = key
        self.regions[id(region)] = region
        self.by_ptr.setdefault(ptr, []).append(region)
        self._join(region, t)
        return True

    def _upgrade(self, ptr: int) -> None:
        """A second tensor on a plain tensor's memory: give the plain one a region."""
        first = self.plain.pop(ptr)()
        if first is None:
            return
        s0 = first.stride(0)
        region = Region(ptr, 0, s0, s0, first.element_size())
        region.dense = id(first)
        self.regions[id(region)] = region
        self.by_ptr[ptr] = [region]
        self._join(region, first)

    def _join(self, region: Region, t: torch.Tensor) -> None:
        key = id(t)
        # The callback finds the region through ``seen``: no reference cycle to collect.
        region.members[key] = weakref.ref(t, lambda _, key=key: self._forget(key))
        self.seen[key] = region

    def _forget(self, key: int) -> None:
        region = self.seen.pop(key, None)
        if region is None:
            return
        if type(region) is int:  # a plain tensor (unless its pointer moved to a region)
            ref = self.plain.get(region)
            if ref is not None and ref() is None:
                del self.plain[region]
            return
        region.members.pop(key, None)
        if region.dense == key:
            region.dense = None
        if not region.members:
            del self.regions[id(region)]
            siblings = self.by_ptr.get(region.ptr)
            if siblings is not None:
                siblings.remove(region)
                if not siblings:
                    del self.by_ptr[region.ptr]

    def reindex(self, flat: torch.Tensor) -> None:
        """Row i of every region takes row flat[i] (flat: (N,) ancestor rows)."""
        n = self.n
        for ref in list(self.plain.values()):
            t = ref()
            if t is not None:
                t.copy_(t.index_select(0, flat))
        for region in list(self.regions.values()):
            rows = region.view(n)
            if rows is not None:
                rows.copy_(rows.index_select(0, flat))
