"""What an estimate did and could not do, recorded as it happens and rendered to text once.

:func:`pdrkit.heading.estimate_heading` records every decision in one :class:`HeadingLog`.  Most
entries are plain text; two depend on how the estimate ends and are typed events, rendered only when
the outcome is known:

* :class:`NoTrueNorth`: "headings are magnetic" holds only if the final reference is magnetic (north
  may come from the phone's orientation, referred to true north, after the compass is dropped);
* :class:`CompassDropped`: the magnetometer gives no north; what replaces it (the phone's orientation,
  or nothing: a relative heading) is known only after the orientation stream was screened.
"""

from __future__ import annotations

from dataclasses import dataclass, field

__all__ = ["HeadingLog", "Outcome", "NoTrueNorth", "CompassDropped"]


@dataclass(frozen=True)
class Outcome:
    """How the estimate ended: its reference (true, magnetic, relative) and where north came from
    ("magnetometer", "orientation" or None)."""

    reference: str
    north_source: str | None


@dataclass(frozen=True)
class NoTrueNorth:
    """No declination: the headings are magnetic (said only if they are, in the end)."""

    def render(self, outcome: Outcome) -> str | None:
        """The skipped entry for ``outcome``: said only when the headings are magnetic.

        Parameters
        ----------
        outcome : Outcome
            How the estimate ended.

        Returns
        -------
        str or None
            The ``"true north: ..."`` entry when ``outcome.reference`` is ``"magnetic"``, else None.
        """
        if outcome.reference != "magnetic":
            return None
        return "true north: no GPS fix, --location or --declination, so headings are magnetic"


@dataclass(frozen=True)
class CompassDropped:
    """The magnetometer gives no north, for the reason ``why``."""

    why: str

    def render(self, outcome: Outcome) -> str:
        """The skipped entry for ``outcome``: ``why``, and what gives north instead.

        Parameters
        ----------
        outcome : Outcome
            How the estimate ended.

        Returns
        -------
        str
            ``"magnetometer heading: <why>: <instead>"``, ``<instead>`` north from the phone's
            orientation when ``outcome.north_source`` is ``"orientation"``, else the gyroscope's
            heading relative to the start.
        """
        instead = ("north from the phone's orientation instead" if outcome.north_source == "orientation"
                   else "the heading is the gyroscope's, relative to the start")
        return f"magnetometer heading: {self.why}: {instead}"


@dataclass
class HeadingLog:
    """Notes (decisions and assumptions) and skipped items (``"what: why"``) of one estimate, in the
    order they happen."""

    _skipped: list = field(default_factory=list)
    _notes: list = field(default_factory=list)

    def note(self, text: str) -> None:
        """A decision or assumption.

        Parameters
        ----------
        text : str
            The note, one line; kept as given, in order.
        """
        self._notes.append(text)

    def skip(self, entry) -> None:
        """Something not computed: a ``"what: why"`` string, or an event rendered at the end.

        Parameters
        ----------
        entry : str, NoTrueNorth or CompassDropped
            A string is kept as given; any other entry needs a ``render(outcome)`` method returning
            a string or None (None: left out), called by :meth:`render`.
        """
        self._skipped.append(entry)

    def render(self, outcome: Outcome) -> tuple[list, list]:
        """``(skipped, notes)`` as lists of strings, the events rendered for ``outcome``.

        Parameters
        ----------
        outcome : Outcome
            How the estimate ended, passed to each event's ``render``.

        Returns
        -------
        skipped : list of str
            The skipped entries in the order they were added; events that render to None are left
            out.
        notes : list of str
            The notes in the order they were added (a copy).
        """
        skipped = []
        for entry in self._skipped:
            text = entry if isinstance(entry, str) else entry.render(outcome)
            if text is not None:
                skipped.append(text)
        return skipped, list(self._notes)
