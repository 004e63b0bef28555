// wheelchair-nav dashboard: the one place that turns the service's statuses and reasons into a caregiver's
// sentence. The API keeps its precise reasons (ids, metres, limits, the planner's terms); the page says what
// happened and what to do, naming chairs by their names, with no ids, URLs, coordinates or internal terms.
//
// PlainWords.say(kind, text, context) → {text, offer}
//   kind     'reason'   why a trip ended, or why a chair is stopped or offline
//            'waiting'  what a trip is waiting for (its `waiting_for`)
//            'refusal'  an answer that refused a request (context.status: its HTTP status; text: `detail`)
//            'outcome'  an agenda occurrence's reason ('chair busy', 'skipped', ...) and its detail
//            'invalid'  one problem of a 422 answer (its `msg`; context.field: its `loc` after 'body', dotted)
//   context  {name(id) → the chair's name, chair: the name of the chair the text is about, destination,
//             status: the trip's or the HTTP status}
//   offer    'wait' when the sentence offers to queue for a taken place (the page shows a button for it)
// PlainWords.chairStatus(status), PlainWords.tripStatus(status) → {icon, label, tone}: every status shown as
// an icon and a word, never by colour alone. PlainWords.severity(severity) → how urgent an alert is, in words.
(function () {
  'use strict';

  const CHAIR_STATUS = {
    idle: { icon: '✓', label: 'idle', tone: 'ok' },
    busy: { icon: '▶', label: 'on a trip', tone: 'busy' },
    stopped: { icon: '■', label: 'stopped', tone: 'stop' },
    offline: { icon: '⚠', label: 'cannot be reached', tone: 'warn' },
  };
  const TRIP_STATUS = {
    queued: { icon: '◔', label: 'getting ready', tone: 'busy' },
    running: { icon: '▶', label: 'on its way', tone: 'busy' },
    succeeded: { icon: '✓', label: 'arrived', tone: 'ok' },
    failed: { icon: '✗', label: 'did not arrive', tone: 'stop' },
    cancelled: { icon: '⊘', label: 'cancelled', tone: 'warn' },
    interrupted: { icon: '⚠', label: 'interrupted', tone: 'warn' },
  };

  function statusOf(table, status) {
    return table[status] || { icon: '?', label: String(status || 'unknown'), tone: 'warn' };
  }

  // ----- tidying whatever text is left -----------------------------------------------------------------

  const URL = /\b(?:wss?|https?):\/\/[^\s)]+/g;
  const POINT = /\s*(?:at |from |to )?\(-?\d+(?:\.\d+)?(?:e-?\d+)?,\s*-?\d+(?:\.\d+)?(?:e-?\d+)?\)/g;
  const TERMS = [
    [/\bpre-flight\b/g, 'the check before setting off'],
    [/\bspots\b/g, 'parking places'],
    [/\bspot\b/g, 'parking place'],
    [/\bposes?\b/g, 'position'],
    [/\brosbridge\b/gi, 'the chair\'s connection'],
    [/\bcontrol capacity\b/g, 'its turn to move'],
    [/\blease\b/g, 'hold on the floor'],
  ];

  function chairNames(text, context) {
    return text.replace(/\bchair (\d+)\b/g, (_, id) => nameOf(context, id));
  }

  function nameOf(context, id) {
    const name = context && typeof context.name === 'function' ? context.name(Number(id)) : null;
    return name || 'another chair';
  }

  function tidy(text, context) {
    let out = chairNames(String(text || ''), context).replace(URL, 'the chair').replace(POINT, '');
    for (const [pattern, words] of TERMS) out = out.replace(pattern, words);
    out = out.replace(/\s{2,}/g, ' ').replace(/\s+([,.;:)])/g, '$1').trim();
    return out;
  }

  function sentence(text) {
    const out = String(text || '').trim();
    if (!out) return '';
    const first = out.charAt(0).toUpperCase() + out.slice(1);
    return /[.!?…]$/.test(first) ? first : `${first}.`;
  }

  // "the passage by the dining room wall at (14.0, 6.0)" → "the passage by the dining room wall"
  function place(label, context) {
    return tidy(label, context).replace(/^the narrow stretch along the (.+?) from\b.*$/, 'the narrow stretch along the $1');
  }

  // ----- the rules, most particular first ----------------------------------------------------------

  function subject(context) {
    return (context && context.chair) || 'The chair';
  }

  function where(context) {
    return (context && context.destination) || 'its destination';
  }

  const REASONS = [
    [/^cancelled by a caregiver/, () => 'A caregiver cancelled the trip.'],
    [/^emergency stop(?: \(its request did not complete\))?(?:: (.*))?$/, (m, c) => (
      m[1] ? `Stopped with the emergency stop (${tidy(m[1], c)}). Check on the rider, then release the chair.`
        : 'Stopped with the emergency stop. Check on the rider, then release the chair.')],
    [/^lost contact with chair (\d+)/, (m, c) => (
      `The service lost contact with ${nameOf(c, m[1])}. Someone must go to it and check on the rider.`)],
    [/^chair driver not healthy/, (m, c) => `${subject(c)} could not be reached, so it did not set off.`],
    [/^chair (\d+) is still not healthy/, (m, c) => `${nameOf(c, m[1])} still cannot be reached.`],
    [/^pre-flight \w+: (.*)$/, (m, c) => {
      if (/enclosed|no route|no gap wide enough|cannot be reached|no way/i.test(m[1])) {
        return `No way leads to ${where(c)} that ${subject(c)} fits through, so it stayed where it was.`;
      }
      if (/budget|took too long|timeout/i.test(m[1])) {
        return `Working out the way to ${where(c)} took too long, so ${subject(c)} stayed where it was.`;
      }
      return `${subject(c)} would not have got to ${where(c)} (the service tried the trip out first), so it stayed where it was.`;
    }],
    [/^no route: /, (m, c) => `No way leads to ${where(c)} from where ${subject(c)} is.`],
    [/^blocked: .*\bstalled\b|^stalled\b/, (m, c) => `${subject(c)} got stuck on the way and could not find a way on.`],
    [/^blocked: /, (m, c) => `${subject(c)} could not find a way on.`],
    [/^timeout after/, (m, c) => `${subject(c)} took far longer than planned, so it stopped trying.`],
    [/^waited \S+ s for other chairs/, (m, c) => `${subject(c)} waited too long for other chairs, so it stopped trying.`],
    [/its place did not become free in time/, (m, c) => `Its place at ${where(c)} did not become free in time.`],
    [/^cannot start: /, (m, c) => `${subject(c)} could not start.`],
    [/the chair moved while waiting to depart/, (m, c) => `${subject(c)} was moved while it waited to leave. Send it again.`],
    [/^chair (\d+) cannot be driven: /, (m, c) => `${nameOf(c, m[1])}'s connection is too slow to drive it safely.`],
    [/^stranded: /, (m, c) => `The service lost track of this trip and stopped ${subject(c)}. Check on the rider.`],
    [/^internal error/, (m, c) => `Something went wrong in the service, and ${subject(c)} was stopped. Check on the rider.`],
    [/could not renew the floor's lease|floor was taken over|stopped: /, (m, c) => (
      `The service stopped driving ${subject(c)} on the way. Check on the rider, then release the chair.`)],
  ];

  const WAITS = [
    [/^waiting for control capacity/, () => 'Waiting for its turn: the service is already driving as many chairs as it can.'],
    [/^waiting for a free spot at (.+?) \(/, (m) => `Waiting for a free parking place at ${m[1]}.`],
    [/^waiting for a free spot at (.+)$/, (m) => `Waiting for a free parking place at ${m[1]}.`],
    [/^waiting for \(.*?\) to be free/, () => 'Waiting for its place to be free.'],
    [/^waiting for chair (\d+) to clear (.+)$/, (m, c) => `Waiting for ${nameOf(c, m[1])} to clear ${place(m[2], c)}.`],
    [/^waiting for another chair to clear (.+)$/, (m, c) => `Waiting for another chair to clear ${place(m[1], c)}.`],
    [/^following chair (\d+) through (.+)$/, (m, c) => `Following ${nameOf(c, m[1])} through ${place(m[2], c)}.`],
    [/^waiting for chair (\d+) to (pass|move) before turning/, (m, c) => (
      `Waiting for ${nameOf(c, m[1])} to ${m[2]} before turning into its place.`)],
    [/^waiting for a way past chair (\d+)/, (m, c) => `Waiting for a way past ${nameOf(c, m[1])}.`],
    [/^waiting for chair (\d+) at .+ to make way/, (m, c) => `Waiting for ${nameOf(c, m[1])} to make way.`],
    [/^making way for chair (\d+)/, (m, c) => `Making way for ${nameOf(c, m[1])}.`],
    [/^letting chair (\d+) reach its place first/, (m, c) => (
      `Letting ${nameOf(c, m[1])} reach its place first: parked here, it would be in the way.`)],
    [/^waiting for chair (\d+), parked .+, to move out of the way/, (m, c) => (
      `Waiting for ${nameOf(c, m[1])}, parked in the way, to move.`)],
  ];

  const REFUSALS = [
    [/^all (\d+) spots? at (.+?) are taken/, (m) => ({
      text: Number(m[1]) === 1 ? `The only parking place at ${m[2]} is taken — wait for it?`
        : `All ${m[1]} parking places at ${m[2]} are taken — wait for one?`,
      offer: 'wait',
    })],
    [/send "wait": true/, () => ({ text: 'That place is taken — wait for it?', offer: 'wait' })],
    [/the spot at (.+) was just taken by another trip/, (m) => `Another chair has just taken the last place at ${m[1]}. Try again.`],
    [/^chair (\d+) is busy on trip/, (m, c) => `${nameOf(c, m[1])} is already on a trip.`],
    [/^chair (\d+) is stopped \(/, (m, c) => `${nameOf(c, m[1])} is stopped. Check on the rider and release it first.`],
    [/^chair (\d+) is offline/, (m, c) => `${nameOf(c, m[1])} cannot be reached right now.`],
    [/^chair (\d+) is (\w+), not stopped/, (m, c) => `${nameOf(c, m[1])} is not stopped: there is nothing to release.`],
    [/^chair (\d+) is still not healthy/, (m, c) => `${nameOf(c, m[1])} still cannot be reached, so it cannot be released yet.`],
    [/^chair (\d+) is on a trip/, (m, c) => `${nameOf(c, m[1])} is on a trip; try again when it has ended.`],
    [/^trip (\d+) has already ended/, () => 'That trip has already ended.'],
    [/^routine (\d+) was changed by another request/, () => 'Someone changed this routine at the same moment. Look again, then try again.'],
    [/^the occurrence of routine .* has already run/, () => 'That one has already run, so it cannot be skipped.'],
    [/a chair named .* already exists/, () => 'A chair with that name exists already.'],
    [/^chair (\d+) already has routine \d+(?: \('(.*?)'\))? at (\d\d:\d\d)/, (m, c) => (
      `${nameOf(c, m[1])} already has a routine at ${m[3]}${m[2] ? ` (${m[2]})` : ''}. Change or delete that one instead.`)],
  ];

  // What a field is called on the page, by its place in the request body.
  const FIELDS = [
    [/^schedule\.times/, 'The time'],
    [/^schedule\.days/, 'The days'],
    [/^schedule\.at/, 'The date and time'],
    [/^schedule\.cron/, 'The timetable'],
    [/^schedule/, 'When'],
    [/^destination/, 'The destination'],
    [/^chair_id/, 'The chair'],
    [/^label/, 'The name'],
    [/^start_date/, 'The first day'],
    [/^end_date/, 'The last day'],
    [/^timezone/, 'The time zone'],
    [/^date/, 'The day'],
    [/^time/, 'The time'],
  ];

  const PROBLEMS = [
    [/is not a time of day/, () => 'The time must be written like 14:30 (from 00:00 to 23:59).'],
    [/ is in the past/, () => 'That time has already passed: choose a later one.'],
    [/give exactly one of 'at'/, () => 'Choose when: a time every day, on some days, or once.'],
    [/'days' goes with 'times'/, () => 'Days go with a time of day.'],
    [/^no route from chair (\d+)'s pose to '(.+?)'/, (m, c) => (
      `No way leads from where ${nameOf(c, m[1])} is to ${m[2]}, so the routine could not run.`)],
    [/^unknown destination '(.+?)'/, (m) => `There is no destination called ${m[1]} on this floor.`],
    [/^end_date .* is before start_date/, () => 'The last day is before the first day.'],
    [/has no occurrence on/, () => 'The routine does not run then.'],
    [/at most (\d+) characters/, (m, c) => `${c.fieldName} is too long: at most ${m[1]} characters.`],
    [/Field required|field required/, (m, c) => `${c.fieldName} is missing.`],
    [/never fires|can never fire/, () => 'That timetable never comes round.'],
  ];

  // An agenda occurrence without a trip: its `reason` code, and the service's `detail`.
  const OUTCOMES = {
    skipped: 'skipped',
    'routine disabled': 'the routine was paused',
    'routine deleted': 'the routine was deleted',
    'chair busy': 'the chair was on another trip',
    'chair stopped': 'the chair was stopped',
    'chair offline': 'the chair could not be reached',
    'service down': 'the service was not running',
    'cannot run': 'it could not be started',
  };

  function apply(rules, text, context) {
    for (const [pattern, make] of rules) {
      const match = pattern.exec(text);
      if (match) return make(match, context || {});
    }
    return null;
  }

  function say(kind, text, context = {}) {
    const raw = String(text || '').trim();
    if (kind === 'refusal') {
      const status = context.status;
      if (status === 'unreachable') return { text: 'The service did not answer. Try again when it is back.' };
      if (status === 401) return { text: 'The service no longer accepts this key. Please sign in again.' };
      if (status === 403) return { text: 'This needs a caregiver key.' };
      if (status === 503) return { text: 'The service is busy right now. Try again in a moment.' };
      const found = apply(REFUSALS, raw, context);
      if (found) return typeof found === 'string' ? { text: found } : found;
      if (status === 404) return { text: 'It is no longer there: someone may have removed it.' };
      return { text: sentence(tidy(raw, context)) || 'The service refused it.' };
    }
    if (kind === 'waiting') {
      const found = apply(WAITS, raw, context);
      if (found) return { text: found };
      return { text: sentence(tidy(raw, context).replace(/^waiting for /, 'Waiting for ')) };
    }
    if (kind === 'invalid') {
      const field = String((context && context.field) || '');
      const named = FIELDS.find(([pattern]) => pattern.test(field));
      const withName = { ...context, fieldName: named ? named[1] : 'A value' };
      const message = raw.replace(/^Value error, /, '');
      const found = apply(PROBLEMS, message, withName);
      if (found) return { text: found };
      return { text: sentence(`${withName.fieldName}: ${tidy(message, context)}`) };
    }
    if (kind === 'outcome') {
      const code = (context && context.code) || raw;
      const words = OUTCOMES[code];
      return { text: words || sentence(tidy(raw, context)).replace(/\.$/, '') };
    }
    // 'reason'
    const found = apply(REASONS, raw, context);
    if (found) return { text: found };
    return { text: sentence(tidy(raw, context)) };
  }

  const SEVERITY = { critical: 'urgent', warning: 'needs a look', info: 'for information' };

  window.PlainWords = {
    say,
    chairStatus: (status) => statusOf(CHAIR_STATUS, status),
    tripStatus: (status) => statusOf(TRIP_STATUS, status),
    severity: (severity) => SEVERITY[severity] || String(severity),
  };
})();
