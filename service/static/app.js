// wheelchair-nav dashboard: one page, plain JavaScript, no build step, no external resources.
//
// Signs in with an API key (kept in sessionStorage), learns the key's role from GET /auth/whoami, and
// polls the REST API once a second: chairs, trips, the chosen floor plan and the telemetry of running
// trips. Caregivers get the buttons that change state; viewers get none. Every string that comes from
// the service is put into the page as text (textContent / SVG text nodes), never as HTML.
(function () {
  'use strict';

  const KEY_STORAGE = 'wheelchair-nav.api-key';
  const PLAN_STORAGE = 'wheelchair-nav.floorplan';
  const POLL_MS = 1000;
  const REQUEST_TIMEOUT_MS = 10000; // a request unanswered this long counts as no answer
  const REPORT_TIMEOUT_MS = 90000; // a report may take a while to draw
  const DOWN_AFTER_FAILURES = 2; // polls answered with an error before the page counts the service as down
  // A bridged chair's pose older than this is not a working link (the service's LINK_TIMEOUT_S is at most 1 s).
  const LINK_POSE_MAX_AGE_S = 1.0;
  const HIDDEN_POLL_MS = 5000; // tab in the background
  const PATH_REFRESH_MS = 60000; // a running trip's whole path again, now and then
  const PLAN_REFRESH_MS = 15000;
  const AGENDA_REFRESH_MS = 30000;
  const AGENDA_RETRY_MS = 300000; // re-ask a service without an agenda every five minutes
  const AGENDA_LIMIT = 200; // occurrences of the day shown at most
  const ROUTINES_REFRESH_MS = 30000;
  const DELETE_CONFIRM_MS = 5000; // a Delete tap asks again; the second tap must follow within this
  const ALERTS_REFRESH_MS = 3000; // open alerts: a few seconds late at most, and at once after an action
  const ALERTS_PUSHED_REFRESH_MS = 30000; // while GET /events streams, a change is pushed: ask now and then only
  const EVENTS_RETRY_MS = 3000; // a broken event stream is opened again after this (polling goes on meanwhile)
  const EVENT_POLL_DEBOUNCE_MS = 150; // a burst of pushed changes makes one refresh
  const ALARM_MUTE_STORAGE = 'wheelchair-nav.alarm-muted'; // per device: a tablet keeps its choice
  const ALARM_BEEP_EVERY_MS = 1500;
  const ALERTS_RETRY_MS = 300000; // a service without alerts is asked again every five minutes
  const ALERTS_PAGE = 50;
  // The trip report's smallest words (planner/plot.py: annotations and legends at 7 pt) are drawn at least
  // MIN_TEXT_PX high, so the figure opens at that scale and scrolls in its box.
  const REPORT_SMALLEST_PT = 7;
  const MIN_TEXT_PX = 14;
  const SEVERITY_RANK = { critical: 0, warning: 1, info: 2 };
  const RECENT_KEEP_MS = 120000; // a finished trip's path stays on the map this long
  const RECENT_COUNT = 10;
  const MAX_PATH_POINTS = 400;
  const SVG_NS = 'http://www.w3.org/2000/svg';
  // Okabe–Ito: distinguishable with every common colour-vision deficiency.
  const CHAIR_COLOURS = ['#0072B2', '#E69F00', '#CC79A7', '#56B4E9', '#009E73', '#D55E00', '#000000', '#F0E442'];
  const ACTIVE = new Set(['queued', 'running']);

  // Statuses and the service's reasons in a caregiver's words: words.js (PlainWords), the one place for them.
  const Words = window.PlainWords;

  const $ = (id) => document.getElementById(id);

  const state = {
    key: null,
    role: null, // 'caregiver' | 'viewer'
    roleKnown: false,
    generation: 0, // bumped on sign-in/out so stale responses are dropped
    timer: null,
    inFlight: false,
    again: false,
    plans: [],
    plansFetchedAt: 0,
    planId: null,
    plan: null,
    planVersion: null,
    bounds: null,
    chairs: [],
    trips: new Map(), // id -> trip (the latest page plus the chairs' current trips)
    paths: new Map(), // trip id -> {points: [[x, y]], fetchedAt, final}
    spots: [], // GET /floorplans/{id}/spots: every parking spot and whether it is free
    agenda: { available: null, items: [], fetchedAt: 0, date: null },
    timezone: null, // the home's IANA zone, as the service says
    routines: { available: null, items: [], fetchedAt: 0 }, // GET /routines
    alerts: { available: null, items: [], fetchedAt: 0 }, // GET /alerts?state=unresolved: open and acknowledged
    links: new Map(), // bridged chair id -> its `link` (GET /chairs/{id}): up or down, latency
    waitOffer: null, // a send refused for a taken place: {chairId, destination}, offered again with wait: true
    sent: null, // the last trip sent from this page: {tripId, chairId}; its message follows the trip's status
    editingRoutine: null, // the routine the form edits (PATCH), or null: the form makes a new one
    failures: 0, // polls failed in a row
    events: { connected: false, lastId: null, abort: null, retry: null, debounce: null }, // GET /events
  };

  // ----- API ---------------------------------------------------------------------------------------

  class ApiError extends Error {
    constructor(status, message, body = null) {
      super(message);
      this.status = status;
      this.body = body; // the answer's JSON, for the words shown to a person
    }
  }

  // No answer at all: the service is down, the network is, or it did not answer in time.
  class Unreachable extends Error {}

  function detailText(body, status) {
    if (body && typeof body.detail === 'string') return body.detail;
    if (body && Array.isArray(body.detail)) {
      return body.detail.map((d) => (d && d.msg) || JSON.stringify(d)).join('; ');
    }
    return `HTTP ${status}`;
  }

  async function api(path, { method = 'GET', body, accept = 'application/json', timeoutMs = REQUEST_TIMEOUT_MS } = {}) {
    const headers = { Authorization: `Bearer ${state.key}`, Accept: accept };
    const abort = new AbortController();
    const init = { method, headers, cache: 'no-store', signal: abort.signal };
    if (body !== undefined) {
      headers['Content-Type'] = 'application/json';
      init.body = JSON.stringify(body);
    }
    const timer = setTimeout(() => abort.abort(), timeoutMs);
    let response;
    try {
      response = await fetch(path, init);
    } catch (error) {
      throw new Unreachable(abort.signal.aborted ? 'no answer in time' : 'no answer');
    } finally {
      clearTimeout(timer);
    }
    if (accept !== 'application/json' && response.ok) return response;
    let data = null;
    const text = await response.text();
    if (text) {
      try {
        data = JSON.parse(text);
      } catch (error) {
        data = null;
      }
    }
    if (!response.ok) throw new ApiError(response.status, detailText(data, response.status), data);
    return data;
  }

  // ----- small DOM helpers -------------------------------------------------------------------------

  function el(tag, attrs = {}, ...children) {
    const node = document.createElement(tag);
    for (const [name, value] of Object.entries(attrs)) {
      if (value === undefined || value === null || value === false) continue;
      if (name === 'text') node.textContent = value;
      else if (name === 'className') node.className = value;
      else node.setAttribute(name, value === true ? '' : String(value));
    }
    for (const child of children) if (child) node.append(child);
    return node;
  }

  function svg(tag, attrs = {}, text) {
    const node = document.createElementNS(SVG_NS, tag);
    for (const [name, value] of Object.entries(attrs)) {
      if (value !== undefined && value !== null) node.setAttribute(name, String(value));
    }
    if (text !== undefined) node.textContent = text;
    return node;
  }

  function svgTitle(text) {
    return svg('title', {}, text);
  }

  function statusPill(info, extraClass) {
    const pill = el('span', { className: `pill tone-${info.tone}${extraClass ? ` ${extraClass}` : ''}` });
    pill.append(el('span', { 'aria-hidden': 'true', text: info.icon }), ` ${info.label}`);
    return pill;
  }

  // Keep one element per key, in order, updating in place so buttons survive the once-a-second refresh.
  function syncList(list, items, keyOf, create, update) {
    const existing = new Map();
    for (const child of Array.from(list.children)) existing.set(child.dataset.key, child);
    let previous = null;
    for (const item of items) {
      const key = String(keyOf(item));
      let node = existing.get(key);
      if (node) existing.delete(key);
      else {
        node = create(item);
        node.dataset.key = key;
      }
      update(node, item);
      const wanted = previous ? previous.nextSibling : list.firstChild;
      if (node !== wanted) list.insertBefore(node, wanted);
      previous = node;
    }
    for (const node of existing.values()) node.remove();
  }

  function fmtNumber(value, digits = 1) {
    return Number.isFinite(value) ? value.toFixed(digits) : '–';
  }

  function fmtDuration(seconds) {
    if (!Number.isFinite(seconds)) return '–';
    const s = Math.max(0, Math.round(seconds));
    if (s < 60) return `${s} s`;
    const m = Math.floor(s / 60);
    if (m < 60) return `${m} min ${s % 60} s`;
    return `${Math.floor(m / 60)} h ${m % 60} min`;
  }

  // ----- the home's clock: every time on the page is the care home's (WHEELCHAIR_NAV_TIMEZONE) ----------

  // The zone comes from the service (GET /agenda names it with the home's today); until it has answered,
  // and if it never does, the device's own zone is used and the header says so.
  const clockFormats = new Map();

  function clockFormat(seconds) {
    const key = `${state.timezone || ''}|${seconds}`;
    let format = clockFormats.get(key);
    if (!format) {
      const options = { hour: '2-digit', minute: '2-digit', hourCycle: 'h23' };
      if (seconds) options.second = '2-digit';
      if (state.timezone) options.timeZone = state.timezone;
      format = new Intl.DateTimeFormat('en-GB', options);
      clockFormats.set(key, format);
    }
    return format;
  }

  function fmtClock(value, { seconds = true } = {}) {
    const date = value instanceof Date ? value : new Date(value);
    if (Number.isNaN(date.getTime())) return '';
    return clockFormat(seconds).format(date);
  }

  // A day the service named ("2026-12-24", the home's date) in words: "Thursday 24 December".
  function fmtDay(isoDate) {
    const [year, month, day] = String(isoDate).split('-').map(Number);
    if (!year || !month || !day) return String(isoDate);
    return new Intl.DateTimeFormat('en-GB', { weekday: 'long', day: 'numeric', month: 'long', timeZone: 'UTC' })
      .format(new Date(Date.UTC(year, month - 1, day)));
  }

  function setTimezone(name) {
    if (!name || name === state.timezone) return;
    try {
      new Intl.DateTimeFormat('en-GB', { timeZone: name }); // this browser knows the zone
    } catch (error) {
      return;
    }
    state.timezone = name;
    renderClock();
  }

  function renderClock() {
    $('home-clock').hidden = false;
    $('clock-time').textContent = fmtClock(new Date(), { seconds: false });
    const zone = state.timezone ? `${state.timezone.replace(/_/g, ' ')} time` : "this device's time";
    if ($('clock-zone').textContent !== zone) $('clock-zone').textContent = zone;
    $('home-clock').setAttribute('aria-label', `Time at the home: ${$('clock-time').textContent}, ${zone}`);
  }

  function unitName() {
    return state.plan && state.plan.units === 'paper' ? 'units' : 'm';
  }

  // ----- sign-in and role --------------------------------------------------------------------------

  async function signIn(key, { remembered = false } = {}) {
    const error = $('sign-in-error');
    error.textContent = '';
    state.key = key;
    try {
      await api('floorplans?limit=1'); // any read: does the service accept this key at all?
    } catch (failure) {
      state.key = null;
      if (failure instanceof ApiError && failure.status === 401) {
        sessionStorage.removeItem(KEY_STORAGE);
        error.textContent = remembered
          ? 'The saved key is no longer accepted. Please enter your API key again.'
          : 'This API key was not accepted. Check it and try again.';
      } else {
        error.textContent = `Could not sign in: ${refusal(failure).text}`;
      }
      showSignIn();
      return false;
    }
    await learnRole();
    sessionStorage.setItem(KEY_STORAGE, key);
    state.generation += 1;
    await refreshAgenda().catch(() => {}); // the home's zone and today before anything is drawn
    showDashboard();
    renderClock();
    pollNow();
    startEvents(state.generation);
    return true;
  }

  // ----- pushed changes: GET /events ------------------------------------------------------------------

  // The stream is read with fetch, not EventSource: EventSource cannot send the Authorization header, and a key
  // in the URL would end up in logs. Every pushed change makes one refresh at once (a burst makes one); the
  // one-second poll goes on for the chairs' positions, and takes over alone while the stream is broken.
  async function startEvents(generation) {
    const feed = state.events;
    if (!state.key || generation !== state.generation) return;
    const abort = new AbortController();
    feed.abort = abort;
    const headers = { Authorization: `Bearer ${state.key}`, Accept: 'text/event-stream' };
    if (feed.lastId !== null) headers['Last-Event-ID'] = feed.lastId;
    try {
      const response = await fetch('events', { headers, cache: 'no-store', signal: abort.signal });
      if (!response.ok || !response.body) throw new Error(`HTTP ${response.status}`);
      feed.connected = true;
      document.body.dataset.events = 'live';
      const reader = response.body.getReader();
      const decoder = new TextDecoder();
      let buffer = '';
      for (;;) {
        const { value, done } = await reader.read();
        if (done) break;
        buffer += decoder.decode(value, { stream: true });
        let end;
        while ((end = buffer.search(/\r?\n\r?\n/)) >= 0) {
          const block = buffer.slice(0, end);
          buffer = buffer.slice(end).replace(/^\r?\n\r?\n/, '');
          if (generation !== state.generation) return;
          onEvent(block);
        }
      }
    } catch (failure) {
      // Refused, broken or aborted: polling goes on; opened again below unless signed out.
    } finally {
      if (feed.abort === abort) {
        feed.connected = false;
        feed.abort = null;
        document.body.dataset.events = 'polling';
        if (state.key && generation === state.generation) {
          feed.retry = setTimeout(() => startEvents(generation), EVENTS_RETRY_MS);
        }
      }
    }
  }

  function stopEvents() {
    const feed = state.events;
    clearTimeout(feed.retry);
    clearTimeout(feed.debounce);
    if (feed.abort) feed.abort.abort();
    feed.abort = null;
    feed.connected = false;
    feed.lastId = null;
    document.body.dataset.events = 'off';
  }

  function onEvent(block) {
    const fields = {};
    for (const line of block.split(/\r?\n/)) {
      if (!line || line.startsWith(':')) continue; // a comment: the keep-alive ping
      const colon = line.indexOf(':');
      const name = colon < 0 ? line : line.slice(0, colon);
      const value = colon < 0 ? '' : line.slice(colon + 1).replace(/^ /, '');
      fields[name] = fields[name] === undefined ? value : `${fields[name]}\n${value}`;
    }
    if (fields.id !== undefined) state.events.lastId = fields.id;
    const type = fields.event || 'message';
    if (type === 'ready') return;
    if (type === 'resync' || type.startsWith('alert.')) state.alerts.fetchedAt = 0; // read them afresh
    if (type === 'resync') state.routines.fetchedAt = 0;
    const feed = state.events;
    clearTimeout(feed.debounce);
    feed.debounce = setTimeout(pollNow, EVENT_POLL_DEBOUNCE_MS);
  }

  // ----- the alarm: critical alerts nobody has acknowledged -----------------------------------------------

  // A repeating two-tone beep (Web Audio: no sound file to load) while any critical alert is open, until every
  // one is acknowledged or resolved. Muted per device, remembered; a muted alarm still shows. Browsers let a
  // page make sound only after a person has touched it: the audio starts on the first tap or key anywhere.
  const Alarm = (() => {
    let context = null;
    let timer = null;
    let sounding = false;
    let muted = localStorage.getItem(ALARM_MUTE_STORAGE) === 'true';

    function unlock() {
      if (!context && (window.AudioContext || window.webkitAudioContext)) {
        context = new (window.AudioContext || window.webkitAudioContext)();
      }
      if (context && context.state === 'suspended') context.resume().catch(() => {});
    }

    function beep() {
      if (!context || muted) return;
      const now = context.currentTime;
      for (const [offset, pitch] of [[0, 880], [0.25, 660]]) {
        const oscillator = context.createOscillator();
        const gain = context.createGain();
        oscillator.frequency.value = pitch;
        gain.gain.setValueAtTime(0.0001, now + offset);
        gain.gain.exponentialRampToValueAtTime(0.3, now + offset + 0.02);
        gain.gain.exponentialRampToValueAtTime(0.0001, now + offset + 0.2);
        oscillator.connect(gain).connect(context.destination);
        oscillator.start(now + offset);
        oscillator.stop(now + offset + 0.22);
      }
      document.body.dataset.alarmBeeps = String(Number(document.body.dataset.alarmBeeps || 0) + 1);
    }

    function show() {
      document.body.dataset.alarm = !sounding ? 'silent' : muted ? 'muted' : 'sounding';
      const button = $('alarm-mute');
      button.hidden = !sounding && !muted;
      button.setAttribute('aria-pressed', String(muted));
      button.textContent = muted ? '🔕 Alarm muted — unmute' : '🔔 Mute alarm';
    }

    function update(alerts) {
      const due = alerts.some((alert) => alert.severity === 'critical' && alert.state === 'open');
      if (due && !sounding) {
        sounding = true;
        beep();
        timer = setInterval(beep, ALARM_BEEP_EVERY_MS);
      } else if (!due && sounding) {
        sounding = false;
        clearInterval(timer);
        timer = null;
      }
      show();
    }

    function toggleMute() {
      muted = !muted;
      localStorage.setItem(ALARM_MUTE_STORAGE, String(muted));
      unlock();
      show();
    }

    return { unlock, update, toggleMute, show };
  })();

  async function learnRole() {
    // GET /auth/whoami → {"role": "caregiver" | "viewer"}. Never probe with a state-changing request.
    try {
      const me = await api('auth/whoami');
      state.role = me && me.role === 'caregiver' ? 'caregiver' : 'viewer';
      state.roleKnown = Boolean(me && me.role);
    } catch (failure) {
      state.role = 'viewer'; // without knowing, show only what every key may do
      state.roleKnown = false;
    }
  }

  function signOut(message) {
    state.generation += 1;
    clearTimeout(state.timer);
    stopEvents();
    state.key = null;
    state.role = null;
    state.plan = null;
    state.planId = null;
    state.planVersion = null;
    state.plans = [];
    state.plansFetchedAt = 0;
    state.chairs = [];
    state.trips.clear();
    state.paths.clear();
    state.spots = [];
    state.agenda = { available: null, items: [], fetchedAt: 0, date: null };
    state.alerts = { available: null, items: [], fetchedAt: 0 };
    Alarm.update([]);
    state.routines = { available: null, items: [], fetchedAt: 0 };
    state.links.clear();
    state.sent = null;
    stopEditing();
    state.bounds = null;
    state.again = false;
    $('send-chair').dataset.signature = '';
    $('send-destination').dataset.signature = '';
    sessionStorage.removeItem(KEY_STORAGE);
    for (const id of ['attention-list', 'routine-list', 'chair-list', 'running-list', 'recent-list', 'upcoming-list', 'map-static', 'map-dynamic', 'map-labels']) {
      $(id).replaceChildren();
    }
    $('sign-in-error').textContent = message || '';
    showSignIn();
  }

  function showSignIn() {
    $('main').hidden = true;
    $('session').hidden = true;
    $('sign-in').hidden = false;
    const input = $('api-key');
    input.value = '';
    input.focus();
  }

  function showDashboard() {
    const caregiver = state.role === 'caregiver';
    document.body.dataset.role = state.role;
    $('sign-in').hidden = true;
    $('main').hidden = false;
    $('session').hidden = false;
    $('role-badge').dataset.role = state.role;
    $('role-icon').textContent = caregiver ? '✎' : '◉';
    $('role-text').textContent = caregiver ? 'Caregiver' : 'Viewer';
    $('role-note').textContent = caregiver
      ? 'Caregiver key: you can send chairs, cancel trips, and stop and release chairs.'
      : state.roleKnown
        ? 'Viewer key: you can watch. Sending, cancelling and stopping chairs need a caregiver key.'
        : 'The service did not say what this key may do, so only the read-only view is shown.';
    $('send-panel').hidden = !caregiver;
    for (const id of ['send-feedback', 'action-feedback', 'attention-feedback', 'routine-feedback', 'routine-form-feedback']) {
      $(id).textContent = '';
      delete $(id).dataset.tone;
    }
    setConnection('connecting…', 'pending');
  }

  // The live region changes only when the connection does (not every second); the time sits beside it.
  function setConnection(text, tone, updatedAt) {
    const node = $('connection');
    if (node.textContent !== text) node.textContent = text;
    node.parentElement.dataset.tone = tone;
    $('updated-at').textContent = updatedAt ? `· updated ${fmtClock(updatedAt)}` : '';
  }

  // ----- the service out of reach: the page greys out and offers nothing until it answers again ------

  function setReachable(reachable) {
    const was = document.body.dataset.connection;
    document.body.dataset.connection = reachable ? 'live' : 'down';
    const banner = $('offline-banner');
    if (!reachable) {
      const since = state.lastUpdate ? ` What you see is from ${fmtClock(state.lastUpdate)} and may be out of date.` : '';
      banner.textContent = `The service is not answering.${since} Buttons are off until it is back; if a rider needs help, go to them.`;
      banner.hidden = false;
      // Every control off (marked, so that exactly these come back), and no chair offered.
      // (All of them are marked; the next render after the service is back sets each one as it should be.)
      for (const node of document.querySelectorAll('main button, main select, main input, dialog button')) {
        node.disabled = true;
        node.dataset.offline = '1';
      }
    } else if (was === 'down') {
      banner.hidden = true;
      banner.textContent = '';
      for (const node of document.querySelectorAll('[data-offline]')) {
        node.disabled = false;
        delete node.dataset.offline;
      }
    }
  }

  // ----- polling -----------------------------------------------------------------------------------

  function pollNow() {
    clearTimeout(state.timer);
    if (state.inFlight) {
      state.again = true;
      return;
    }
    tick();
  }

  async function tick() {
    const generation = state.generation;
    state.inFlight = true;
    try {
      await refresh(generation);
      if (generation !== state.generation) return;
      state.failures = 0;
      setReachable(true);
      render();
      renderClock();
      state.lastUpdate = new Date();
      setConnection('✓ live', 'ok', state.lastUpdate);
    } catch (failure) {
      if (generation !== state.generation) return;
      if (failure instanceof ApiError && failure.status === 401) {
        signOut('The service no longer accepts this key. Please sign in again.');
        return;
      }
      state.failures = (state.failures || 0) + 1;
      // No answer at all means down at once; an error answer (busy, say) only when it goes on.
      const down = failure instanceof Unreachable || state.failures >= DOWN_AFTER_FAILURES;
      if (down) {
        setReachable(false);
        setConnection('⚠ service not answering — retrying', 'down', state.lastUpdate);
      } else {
        setConnection('⚠ service busy — retrying', 'warn', state.lastUpdate);
      }
    } finally {
      state.inFlight = false;
      // Go on polling; after a sign-out only if someone signed in again meanwhile (pollNow set `again`).
      if (state.key && (generation === state.generation || state.again)) {
        const delay = state.again ? 0 : document.hidden ? HIDDEN_POLL_MS : POLL_MS;
        state.again = false;
        state.timer = setTimeout(tick, delay);
      }
    }
  }

  async function refresh(generation) {
    const now = Date.now();
    // Until a floor is chosen, every chair (to pick the floor most of them are on); then one request a
    // second for the chosen floor: its chairs, its trips and its spots (GET /floorplans/{id}/live).
    if (state.planId === null) {
      state.chairs = await api('chairs');
      if (generation !== state.generation) return;
    }
    if (!state.plan || now - state.plansFetchedAt > PLAN_REFRESH_MS) await refreshPlans();
    if (generation !== state.generation) return;
    if (state.planId !== null) {
      const live = await api(`floorplans/${state.planId}/live`);
      if (generation !== state.generation) return;
      state.chairs = live.chairs;
      state.trips = new Map(live.trips.map((trip) => [trip.id, trip]));
      state.spots = live.spots || [];
      if (state.plan && live.plan_updated_at !== state.planVersion) state.plansFetchedAt = 0;
    } else {
      state.trips = new Map();
      state.spots = [];
    }
    await refreshLinks();
    await refreshPaths();
    const alertsDue = state.alerts.available === false ? ALERTS_RETRY_MS
      : state.events.connected ? ALERTS_PUSHED_REFRESH_MS : ALERTS_REFRESH_MS;
    if (now - state.alerts.fetchedAt > alertsDue) await refreshAlerts();
    const routinesDue = state.routines.available === false ? AGENDA_RETRY_MS : ROUTINES_REFRESH_MS;
    if (now - state.routines.fetchedAt > routinesDue) await refreshRoutines();
    const agendaDue = state.agenda.available === false ? AGENDA_RETRY_MS : AGENDA_REFRESH_MS;
    if (now - state.agenda.fetchedAt > agendaDue) await refreshAgenda();
  }

  async function refreshPlans() {
    // One page of the largest size (GET /floorplans is paginated; X-Total-Count says how many there are).
    const plans = await api('floorplans?limit=500');
    state.plans = plans;
    state.plansFetchedAt = Date.now();
    const stored = Number(sessionStorage.getItem(PLAN_STORAGE));
    let chosen = plans.find((p) => p.id === state.planId) || plans.find((p) => p.id === stored);
    if (!chosen && plans.length) {
      // The plan most chairs stand on (the chairs may not be loaded yet: then the first plan).
      const counts = new Map();
      for (const chair of state.chairs) counts.set(chair.floorplan_id, (counts.get(chair.floorplan_id) || 0) + 1);
      chosen = plans.slice().sort((a, b) => (counts.get(b.id) || 0) - (counts.get(a.id) || 0))[0];
    }
    renderPlanPicker();
    if (!chosen) {
      state.plan = null;
      state.planId = null;
      return;
    }
    if (chosen.id !== state.planId || chosen.updated_at !== state.planVersion || !state.plan) {
      state.plan = await api(`floorplans/${chosen.id}`);
      state.planId = chosen.id;
      state.planVersion = chosen.updated_at;
      state.bounds = null; // redraw the static layer
      renderPlanWarnings();
    }
  }

  function chairsOnPlan() {
    return state.chairs.filter((chair) => chair.floorplan_id === state.planId);
  }

  function tripsOnPlan() {
    const ids = new Set(chairsOnPlan().map((chair) => chair.id));
    return Array.from(state.trips.values()).filter((trip) => ids.has(trip.chair_id));
  }

  function finishedRecently(trip) {
    return trip.finished_at && Date.now() - new Date(trip.finished_at).getTime() < RECENT_KEEP_MS;
  }

  // The paths to draw: every active trip, and each chair's last trip for a while after it ended.
  function tripsWithPaths() {
    const shown = [];
    const lastByChair = new Map();
    for (const trip of tripsOnPlan()) {
      if (trip.status === 'running' || (trip.status === 'queued' && trip.pose)) shown.push(trip);
      else if (!ACTIVE.has(trip.status) && finishedRecently(trip) && trip.started_at) {
        const last = lastByChair.get(trip.chair_id);
        if (!last || last.id < trip.id) lastByChair.set(trip.chair_id, trip);
      }
    }
    const busyChairs = new Set(shown.map((trip) => trip.chair_id));
    for (const [chairId, trip] of lastByChair) if (!busyChairs.has(chairId)) shown.push(trip);
    return shown;
  }

  async function refreshPaths() {
    const wanted = tripsWithPaths();
    const keep = new Set(wanted.map((trip) => trip.id));
    for (const id of Array.from(state.paths.keys())) if (!keep.has(id)) state.paths.delete(id);
    const now = Date.now();
    await Promise.all(
      wanted.map(async (trip) => {
        const known = state.paths.get(trip.id);
        const ended = !ACTIVE.has(trip.status);
        // The telemetry once when a trip first shows and once when it ends; in between the path grows by
        // the pose of every poll (a tablet per room must not ask for every chair's telemetry each second).
        if (known && (known.final || (!ended && now - known.fetchedAt < PATH_REFRESH_MS))) {
          if (trip.pose) appendPoint(known.points, [trip.pose.x, trip.pose.y]);
          return;
        }
        const ticks = (trip.tick_stats && trip.tick_stats.ticks) || 0;
        const every = Math.max(1, Math.ceil(ticks / MAX_PATH_POINTS));
        const telemetry = await api(`trips/${trip.id}/telemetry?every=${every}`);
        const points = telemetry.samples.map((s) => [s.x, s.y]);
        if (trip.pose) appendPoint(points, [trip.pose.x, trip.pose.y]);
        state.paths.set(trip.id, { points, fetchedAt: now, final: ended });
      }),
    );
  }

  function appendPoint(points, point) {
    const last = points[points.length - 1];
    if (!last || last[0] !== point[0] || last[1] !== point[1]) points.push(point);
  }

  async function refreshAgenda() {
    state.agenda.fetchedAt = Date.now();
    try {
      // No date: the service answers with the home's today, and names the home's time zone.
      const data = await api(`agenda?limit=${AGENDA_LIMIT}`);
      setTimezone(data && data.timezone);
      state.agenda.available = true;
      state.agenda.date = (data && data.date) || null;
      state.agenda.items = (data && Array.isArray(data.items)) ? data.items : [];
    } catch (failure) {
      if (failure instanceof ApiError && failure.status === 401) throw failure;
      // 404 (no agenda yet) or any other answer: hide the panel.
      state.agenda.available = false;
      state.agenda.items = [];
    }
  }

  // A bridged chair's link as the service sees it (the floor's live answer does not carry it).
  async function refreshLinks() {
    const bridged = chairsOnPlan().filter((chair) => chair.driver === 'rosbridge');
    const keep = new Set(bridged.map((chair) => chair.id));
    for (const id of Array.from(state.links.keys())) if (!keep.has(id)) state.links.delete(id);
    await Promise.all(bridged.map(async (chair) => {
      if (chair.link) {
        state.links.set(chair.id, chair.link);
        return;
      }
      const read = await api(`chairs/${chair.id}`);
      state.links.set(chair.id, read.link);
    }));
  }

  // up: the service has a fresh pose over a connected link; down: it has not, so the chair cannot be
  // driven now; unopened: the link is opened when the chair is first sent; none: a simulated chair.
  function linkOf(chair) {
    if (chair.driver !== 'rosbridge') return { kind: 'none', text: '' };
    const link = state.links.get(chair.id) || chair.link;
    if (!link || link.state === 'idle') {
      return { kind: 'unopened', text: 'Link not opened yet: the service connects when the chair is sent.' };
    }
    if (link.state === 'connected' && (link.pose_age_s === null || link.pose_age_s <= LINK_POSE_MAX_AGE_S)) {
      const latency = Number.isFinite(link.latency_ms) ? ` · ${Math.round(link.latency_ms)} ms` : '';
      return { kind: 'up', text: `Link up${latency}` };
    }
    if (link.state === 'connected') {
      return { kind: 'down', text: `Link down: no position from the chair for ${fmtDuration(link.pose_age_s)}` };
    }
    if (link.state === 'connecting') return { kind: 'down', text: 'Link down: connecting…' };
    return { kind: 'down', text: 'Link down: no contact with the chair' };
  }

  function sendable(chair) {
    return chair.status === 'idle' && linkOf(chair).kind !== 'down';
  }

  async function refreshAlerts() {
    state.alerts.fetchedAt = Date.now();
    try {
      const items = await api(`alerts?state=unresolved&limit=${ALERTS_PAGE}`);
      state.alerts.available = true;
      state.alerts.items = Array.isArray(items) ? items : [];
      Alarm.update(state.alerts.items);
    } catch (failure) {
      if (failure instanceof ApiError && failure.status === 401) throw failure;
      if (failure instanceof ApiError && failure.status === 404) {
        state.alerts.available = false; // a service without alerts: stopped chairs and waits are still shown
        state.alerts.items = [];
      } else {
        throw failure; // the service is busy or out of reach: the connection line says so
      }
    }
  }

  // ----- rendering: floor plan ---------------------------------------------------------------------

  function chairColour(chairId) {
    const index = state.chairs.findIndex((chair) => chair.id === chairId);
    return CHAIR_COLOURS[(index < 0 ? chairId : index) % CHAIR_COLOURS.length];
  }

  function planBounds() {
    const plan = state.plan;
    const xs = [];
    const ys = [];
    for (const o of plan.obstacles || []) xs.push(o.x - o.radius, o.x + o.radius), ys.push(o.y - o.radius, o.y + o.radius);
    for (const w of plan.walls || []) {
      const h = (w.thickness || 0) / 2;
      xs.push(w.x1 - h, w.x2 - h, w.x1 + h, w.x2 + h);
      ys.push(w.y1 - h, w.y2 - h, w.y1 + h, w.y2 + h);
    }
    for (const d of plan.destinations || []) xs.push(d.x), ys.push(d.y);
    for (const c of chairsOnPlan()) {
      xs.push(c.pose.x - c.protective_radius, c.pose.x + c.protective_radius);
      ys.push(c.pose.y - c.protective_radius, c.pose.y + c.protective_radius);
    }
    if (!xs.length) xs.push(0, 1), ys.push(0, 1);
    let xmin = Math.min(...xs);
    let xmax = Math.max(...xs);
    let ymin = Math.min(...ys);
    let ymax = Math.max(...ys);
    const span = Math.max(xmax - xmin, ymax - ymin, 1e-6);
    const margin = span * 0.04;
    xmin -= margin;
    xmax += margin;
    ymin -= margin * 2.5; // room for the scale bar
    ymax += margin;
    return { xmin, xmax, ymin, ymax, span };
  }

  function outOfBounds(bounds) {
    return chairsOnPlan().some(
      (c) => c.pose.x < bounds.xmin || c.pose.x > bounds.xmax || c.pose.y < bounds.ymin || c.pose.y > bounds.ymax,
    );
  }

  function niceLength(target) {
    const power = 10 ** Math.floor(Math.log10(target));
    for (const step of [1, 2, 5, 10]) if (step * power >= target) return step * power;
    return 10 * power;
  }

  function renderStaticMap() {
    const plan = state.plan;
    const layer = $('map-static');
    const labels = $('map-labels');
    layer.replaceChildren();
    labels.replaceChildren();
    const b = planBounds();
    state.bounds = b;
    const map = $('map');
    map.setAttribute('viewBox', `${b.xmin} ${-b.ymax} ${b.xmax - b.xmin} ${b.ymax - b.ymin}`);
    // The box takes the plan's proportions (CSS caps its height), so no space is wasted around it.
    map.style.aspectRatio = `${b.xmax - b.xmin} / ${b.ymax - b.ymin}`;
    map.dataset.floorplanId = String(plan.id);
    // Labels at least 12 CSS pixels high however small the map is drawn (a phone in portrait).
    const unitsPerPixel = (b.xmax - b.xmin) / Math.max(1, map.clientWidth);
    const font = Math.max(b.span / 50, 12 * unitsPerPixel);
    state.font = font;
    state.mapWidth = map.clientWidth;
    layer.append(svg('rect', {
      class: 'floor', x: b.xmin, y: -b.ymax, width: b.xmax - b.xmin, height: b.ymax - b.ymin,
    }));

    const walls = svg('g', { class: 'walls' });
    for (const [index, w] of (plan.walls || []).entries()) {
      const line = svg('line', {
        class: 'wall', x1: w.x1, y1: -w.y1, x2: w.x2, y2: -w.y2,
        'stroke-width': Math.max(w.thickness || 0, b.span / 400), 'data-index': index,
      });
      line.append(svgTitle(`${w.label || 'wall'} (${fmtNumber(w.thickness, 2)} ${unitName()} thick)`));
      walls.append(line);
    }
    layer.append(walls);

    const obstacles = svg('g', { class: 'obstacles' });
    for (const [index, o] of (plan.obstacles || []).entries()) {
      const circle = svg('circle', { class: 'obstacle', cx: o.x, cy: -o.y, r: o.radius, 'data-index': index });
      circle.append(svgTitle(`${o.label || `obstacle ${index + 1}`} (radius ${fmtNumber(o.radius, 2)} ${unitName()})`));
      obstacles.append(circle);
    }
    layer.append(obstacles);

    const destinations = svg('g', { class: 'destinations' });
    const s = font * 0.55;
    for (const d of plan.destinations || []) {
      const group = svg('g', { class: 'destination', 'data-name': d.name });
      group.append(svgTitle(`destination: ${d.name}`));
      group.append(svg('path', {
        class: 'destination-mark',
        d: `M ${d.x} ${-d.y - s} L ${d.x + s} ${-d.y} L ${d.x} ${-d.y + s} L ${d.x - s} ${-d.y} Z`,
      }));
      destinations.append(group);
      // Names on top of everything (a parked chair must not hide them).
      // Centred under the marker (neighbouring rooms' names then fit side by side), kept inside the map.
      const half = 0.32 * font * d.name.length;
      const lx = Math.min(Math.max(d.x, b.xmin + half), b.xmax - half);
      labels.append(svg('text', {
        class: 'destination-label', x: lx, y: -d.y + s + font * 0.95, 'font-size': font, 'text-anchor': 'middle',
      }, d.name));
    }
    layer.append(destinations);

    // Scale bar, bottom left: the map is drawn to scale.
    const length = niceLength(b.span / 6);
    const x0 = b.xmin + b.span * 0.02;
    const y0 = -(b.ymin + b.span * 0.035);
    const bar = svg('g', { class: 'scale-bar' });
    bar.append(svgTitle(`scale: this bar is ${length} ${unitName()} long`));
    bar.append(svg('rect', { x: x0, y: y0 - font * 0.25, width: length, height: font * 0.25 }));
    bar.append(svg('text', { x: x0 + length + font * 0.4, y: y0, 'font-size': font }, `${length} ${unitName()}`));
    layer.append(bar);

    $('map-title').textContent = `Floor plan: ${plan.name}`;
    $('floor-title').textContent = `Floor plan: ${plan.name}`;
    $('floor-title').title = plan.name;
  }

  function renderDynamicMap() {
    const layer = $('map-dynamic');
    layer.replaceChildren();
    const b = state.bounds;
    const font = state.font;
    const stroke = b.span / 300;
    const trips = tripsWithPaths();
    const chairsById = new Map(state.chairs.map((chair) => [chair.id, chair]));

    for (const trip of trips) {
      const chair = chairsById.get(trip.chair_id);
      const colour = chairColour(trip.chair_id);
      const group = svg('g', {
        class: `trip ${ACTIVE.has(trip.status) ? 'trip-active' : 'trip-ended'}`, 'data-trip-id': trip.id,
      });
      const path = state.paths.get(trip.id);
      if (path && path.points.length > 1) {
        const polyline = svg('polyline', {
          class: 'path', points: path.points.map(([x, y]) => `${x},${-y}`).join(' '),
          stroke: colour, 'stroke-width': stroke * 1.6, 'data-trip-id': trip.id,
        });
        polyline.append(svgTitle(`the way ${chairName(trip.chair_id)} has driven (${tripStatusInfo(trip).label})`));
        group.append(polyline);
      }
      if (ACTIVE.has(trip.status)) {
        // The destination: a cross and the disk the chair will occupy there.
        const g = trip.destination;
        const r = chair ? chair.protective_radius : font;
        const goal = svg('g', { class: 'goal', 'data-trip-id': trip.id });
        goal.append(svgTitle(`where ${chairName(trip.chair_id)} is going: ${destinationName(trip)}`));
        goal.append(svg('circle', { cx: g.x, cy: -g.y, r, stroke: colour, 'stroke-width': stroke, class: 'goal-disk' }));
        const c = r * 0.6;
        goal.append(svg('path', {
          d: `M ${g.x - c} ${-g.y} L ${g.x + c} ${-g.y} M ${g.x} ${-g.y - c} L ${g.x} ${-g.y + c}`,
          stroke: colour, 'stroke-width': stroke * 1.6, class: 'goal-cross',
        }));
        group.append(goal);
      }
      layer.append(group);
    }

    // Parking spots under the chairs: a box (filled when taken) with a tick for the heading.
    const spotLayer = svg('g', { class: 'spots' });
    const half = Math.max(0.12, font * 0.3);
    for (const spot of state.spots) {
      const group = svg('g', {
        class: `spot spot-${spot.state}`, 'data-destination': spot.destination, 'data-index': spot.index,
        'data-state': spot.state,
      });
      const who = spot.chair_id !== null ? ` (${chairName(spot.chair_id)})` : '';
      const taken = { free: 'free', occupied: 'taken', claimed: 'kept for a chair on its way' }[spot.state] || spot.state;
      group.append(svgTitle(`${spot.destination}, parking place ${spot.index + 1}: ${taken}${who}`));
      group.append(svg('rect', { class: 'spot-box', x: spot.x - half, y: -spot.y - half, width: 2 * half, height: 2 * half }));
      if (spot.theta !== null) {
        group.append(svg('line', {
          class: 'spot-heading', x1: spot.x, y1: -spot.y,
          x2: spot.x + half * Math.cos(spot.theta), y2: -(spot.y + half * Math.sin(spot.theta)),
        }));
      }
      spotLayer.append(group);
    }
    layer.append(spotLayer);

    for (const chair of chairsOnPlan()) {
      const colour = chairColour(chair.id);
      const { x, y, theta } = chair.pose;
      const r = chair.protective_radius;
      const info = Words.chairStatus(chair.status);
      const trip = chair.current_trip_id ? state.trips.get(chair.current_trip_id) : null;
      const waiting = trip && trip.waiting_for;
      const group = svg('g', {
        class: `chair chair-${chair.status}${waiting ? ' chair-waiting' : ''}${linkOf(chair).kind === 'down' ? ' chair-link-down' : ''}`,
        'data-chair-id': chair.id,
        'data-waiting-for': waiting || null,
      });
      group.append(svgTitle(`${chair.name}: ${info.label}${waiting ? ` — ${words('waiting', waiting, trip).text}` : ''}`));
      group.append(svg('circle', {
        class: 'chair-disk', cx: x, cy: -y, r, fill: colour, stroke: colour, 'stroke-width': stroke,
      }));
      group.append(svg('line', {
        class: 'chair-heading', x1: x, y1: -y, x2: x + r * Math.cos(theta), y2: -(y + r * Math.sin(theta)),
        stroke: '#000', 'stroke-width': stroke * 2,
      }));
      group.append(svg('circle', { class: 'chair-centre', cx: x, cy: -y, r: stroke * 1.5 }));
      let label = chair.status === 'idle' || chair.status === 'busy' ? chair.name : `${chair.name} (${info.label})`;
      if (waiting) {
        label = `◔ ${chair.name} (waiting)`;
        // A dotted line to the chair it waits for, when the reason names one on this floor.
        const named = /chair (\d+)/.exec(waiting);
        const other = named ? chairsOnPlan().find((c) => c.id === Number(named[1])) : null;
        if (other) {
          group.append(svg('line', {
            class: 'waits-for', x1: x, y1: -y, x2: other.pose.x, y2: -other.pose.y, 'stroke-width': stroke,
          }));
        }
      }
      // Centred above the disk, but kept inside the map near its edges.
      const half = 0.32 * font * label.length;
      const lx = Math.min(Math.max(x, b.xmin + half), b.xmax - half);
      group.append(svg('text', { class: 'chair-label', x: lx, y: -(y + r) - font * 0.3, 'font-size': font, 'text-anchor': 'middle' }, label));
      layer.append(group);
    }

    const plan = state.plan;
    const chairs = chairsOnPlan();
    $('map-desc').textContent =
      `${plan.name}, drawn to scale: ${(plan.obstacles || []).length} obstacles, ${(plan.walls || []).length} walls, ` +
      `${(plan.destinations || []).length} destinations, ${state.spots.filter((p) => p.state === 'free').length} of ${state.spots.length} spots free. ` +
      chairs.map((c) => `${c.name}: ${Words.chairStatus(c.status).label}.`).join(' ');
  }

  // What the stored plan says will not work (e.g. a destination its chair cannot reach).
  function renderPlanWarnings() {
    const list = $("plan-warnings");
    const warnings = (state.plan && state.plan.warnings) || [];
    list.replaceChildren(...warnings.map((text) => el("li", {}, text)));
    list.hidden = warnings.length === 0;
  }

  function renderPlanPicker() {
    const field = $('plan-picker-field');
    const picker = $('plan-picker');
    field.hidden = state.plans.length < 2;
    const signature = state.plans.map((p) => `${p.id}:${p.name}`).join('|');
    if (picker.dataset.signature !== signature) {
      picker.replaceChildren(...state.plans.map((p) => el('option', { value: p.id, text: p.name })));
      picker.dataset.signature = signature;
    }
    if (state.planId !== null) picker.value = String(state.planId);
  }

  // ----- rendering: chairs -------------------------------------------------------------------------

  function createChairCard(chair) {
    const card = el('li', { className: 'card', 'data-chair-id': chair.id });
    const head = el('div', { className: 'card-head' });
    head.append(el('span', { className: 'swatch', 'aria-hidden': 'true' }), el('h3', { className: 'chair-name' }), el('span', { className: 'status' }));
    const history = el('button', { type: 'button', className: 'secondary action-history', text: 'Alert history' });
    history.setAttribute('aria-label', `Alert history of ${chair.name}`);
    history.addEventListener('click', () => openHistory({ chair_id: chair.id }, `Alert history: ${card.dataset.chairName || chair.name}`));
    card.append(
      head,
      el('p', { className: 'status-reason' }),
      el('p', { className: 'battery' }),
      el('p', { className: 'link-line' }),
      el('div', { className: 'current-trip' }),
    );
    const actions = el('div', { className: 'actions' });
    card.append(actions);
    if (state.role === 'caregiver') {
      const cancel = el('button', { type: 'button', className: 'action-cancel', text: 'Cancel trip' });
      const stop = el('button', { type: 'button', className: 'danger action-stop' });
      stop.append(el('span', { 'aria-hidden': 'true', text: '■ ' }), 'Emergency stop');
      const release = el('button', { type: 'button', className: 'action-release', text: 'Release' });
      cancel.addEventListener('click', () => act(cancel, `trips/${card.dataset.tripId}/cancel`, null, (t) => (
        `${chairName(t.chair_id)}'s trip to ${destinationName(t)} is ${tripStatusInfo(t).label}; the chair stopped where it was.`)));
      stop.addEventListener('click', () => act(stop, `chairs/${chair.id}/stop`, { reason: 'stopped from the dashboard' }, (c) => (
        c.name ? `${c.name} is ${c.status}. Check the chair and its rider, then release it.`
          // 202: the wheels are halted, the record follows when the database answers
          : `${card.dataset.chairName}: the wheels are stopped; the service is still recording the stop.`)));
      release.addEventListener('click', () => act(release, `chairs/${chair.id}/release`, null, (c) => `${c.name} is released and idle.`));
      actions.append(cancel, stop, release);
    }
    actions.append(history);
    return card;
  }

  function updateChairCard(card, chair) {
    const info = Words.chairStatus(chair.status);
    card.dataset.chairName = chair.name;
    card.dataset.status = chair.status;
    card.querySelector('.swatch').style.backgroundColor = chairColour(chair.id);
    card.querySelector('.chair-name').textContent = chair.name;
    card.querySelector('.status').replaceChildren(statusPill(info));
    const reason = card.querySelector('.status-reason');
    reason.textContent = chair.status_reason ? words('reason', chair.status_reason, { chair_id: chair.id }).text : '';
    reason.hidden = !chair.status_reason;
    const batteryValue = chair.battery_percent ?? chair.battery;
    const battery = card.querySelector('.battery');
    battery.hidden = !Number.isFinite(batteryValue);
    battery.textContent = Number.isFinite(batteryValue) ? `Battery ${Math.round(batteryValue)} %` : '';

    const link = linkOf(chair);
    const linkLine = card.querySelector('.link-line');
    linkLine.hidden = link.kind === 'none';
    linkLine.textContent = link.text;
    linkLine.dataset.link = link.kind;
    card.dataset.link = link.kind;

    const trip = chair.current_trip_id ? state.trips.get(chair.current_trip_id) : null;
    const slot = card.querySelector('.current-trip');
    if (trip) slot.replaceChildren(...tripSummary(trip, { withChair: false }));
    else slot.replaceChildren(el('p', { className: 'muted', text: 'No current trip.' }));
    card.dataset.tripId = trip ? String(trip.id) : '';

    if (card.querySelector('.action-cancel')) { // a caregiver's card
      const cancel = card.querySelector('.action-cancel');
      const stop = card.querySelector('.action-stop');
      const release = card.querySelector('.action-release');
      cancel.hidden = !(trip && ACTIVE.has(trip.status));
      stop.hidden = chair.status === 'stopped';
      release.hidden = chair.status !== 'stopped';
      // Several cards have the same buttons: say which chair each one is for.
      cancel.setAttribute('aria-label', trip ? `Cancel trip of ${chair.name} to ${destinationName(trip)}` : 'Cancel trip');
      stop.setAttribute('aria-label', `Emergency stop ${chair.name}`);
      release.setAttribute('aria-label', `Release ${chair.name}`);
    }
  }

  function tripStatusInfo(trip) {
    return Words.tripStatus(trip.status);
  }

  function destinationName(trip) {
    const d = trip.destination;
    return d.name || `(${fmtNumber(d.x, 2)}, ${fmtNumber(d.y, 2)})`;
  }

  function chairName(chairId) {
    const chair = state.chairs.find((c) => c.id === chairId);
    return chair ? chair.name : 'another chair';
  }

  function knownName(chairId) {
    const chair = state.chairs.find((c) => c.id === chairId);
    return chair ? chair.name : null;
  }

  // PlainWords.say with this page's chair names; `about` names the trip (or chair) the text is about.
  function words(kind, text, about = {}, extra = {}) {
    const context = { name: knownName, ...extra };
    if (about.chair_id !== undefined) context.chair = chairName(about.chair_id);
    if (about.destination !== undefined) context.destination = destinationName(about);
    return Words.say(kind, text, context);
  }

  function refusal(failure) {
    if (failure instanceof Unreachable) return Words.say('refusal', '', { status: 'unreachable' });
    const status = failure instanceof ApiError ? failure.status : null;
    const detail = failure instanceof ApiError && failure.body ? failure.body.detail : null;
    if (status === 422 && Array.isArray(detail)) {
      // Each problem in the words of the form's field it is about (`loc` after 'body' or 'query').
      const said = detail.map((problem) => {
        const loc = Array.isArray(problem && problem.loc) ? problem.loc : [];
        const field = loc.filter((part, index) => !(index === 0 && (part === 'body' || part === 'query'))).join('.');
        return Words.say('invalid', (problem && problem.msg) || '', { name: knownName, field }).text;
      });
      return { text: Array.from(new Set(said)).join(' ') };
    }
    return Words.say('refusal', failure.message, { name: knownName, status });
  }

  // Line(s) describing a trip: status, where to, progress bar and ETA while active, outcome after.
  function tripSummary(trip, { withChair = true } = {}) {
    const info = tripStatusInfo(trip);
    const line = el('p', { className: 'trip-line' });
    line.append(statusPill(info, 'trip-status'));
    const spot = trip.spot ? ` (parking place ${trip.spot.index + 1})` : '';
    const routine = trip.routine_id !== null && trip.routine_id !== undefined ? routineName(trip.routine_id) : null;
    line.append(` ${withChair ? `${chairName(trip.chair_id)} → ` : 'to '}${destinationName(trip)}${spot}`);
    if (routine) line.append(el('span', { className: 'trip-routine', text: ` · ${routine}` }));
    const parts = [line];
    if (ACTIVE.has(trip.status) && trip.waiting_for) {
      const wait = el('p', { className: 'trip-waiting' });
      wait.append(el('span', { 'aria-hidden': 'true', text: '◔ ' }), words('waiting', trip.waiting_for, trip).text);
      parts.push(wait);
    }
    if (ACTIVE.has(trip.status)) {
      const percent = Math.round((trip.progress || 0) * 100);
      const bar = el('progress', {
        className: 'progress', max: 100, value: percent, 'aria-label': `How far ${chairName(trip.chair_id)} has come`,
      });
      bar.textContent = `${percent} %`;
      let eta = '';
      if (trip.status === 'queued') eta = trip.waiting_for ? 'waiting to start' : 'checking the way…';
      else if (Number.isFinite(trip.eta_s)) {
        eta = `ETA ${fmtDuration(trip.eta_s)} (about ${fmtClock(new Date(Date.now() + trip.eta_s * 1000), { seconds: false })})`;
      }
      const meta = el('p', { className: 'trip-meta' });
      meta.append(el('span', { className: 'percent', text: `${percent} %` }));
      if (Number.isFinite(trip.distance_remaining)) meta.append(` · ${fmtNumber(trip.distance_remaining)} ${unitName()} to go`);
      if (eta) meta.append(' · ', el('span', { className: 'eta', text: eta }));
      parts.push(bar, meta);
    } else {
      const meta = el('p', { className: 'trip-meta' });
      const when = trip.finished_at ? `ended ${fmtClock(trip.finished_at)}` : '';
      const took = trip.started_at && trip.finished_at
        ? ` after ${fmtDuration((new Date(trip.finished_at) - new Date(trip.started_at)) / 1000)}` : '';
      meta.textContent = `${when}${took}`;
      parts.push(meta);
      if (trip.reason) parts.push(el('p', { className: 'trip-reason', text: words('reason', trip.reason, trip).text }));
    }
    return parts;
  }

  // ----- rendering: trips --------------------------------------------------------------------------

  function createTripItem(trip) {
    const item = el('li', { className: 'trip-item', 'data-trip-id': trip.id });
    item.append(el('div', { className: 'trip-body' }));
    const actions = el('div', { className: 'actions' });
    const report = el('button', { type: 'button', className: 'secondary action-report', text: 'Report' });
    report.setAttribute('aria-label', `Report of ${chairName(trip.chair_id)}'s trip to ${destinationName(trip)}`);
    report.addEventListener('click', () => openReport(trip.id));
    const history = el('button', { type: 'button', className: 'secondary action-history', text: 'Alerts' });
    history.setAttribute('aria-label', `Alerts about ${chairName(trip.chair_id)}'s trip to ${destinationName(trip)}`);
    history.addEventListener('click', () => openHistory({ trip_id: trip.id },
      `Alerts about ${chairName(trip.chair_id)}'s trip to ${destinationName(trip)}`));
    actions.append(report, history);
    if (state.role === 'caregiver') {
      const cancel = el('button', { type: 'button', className: 'action-cancel', text: 'Cancel trip' });
      cancel.setAttribute('aria-label', `Cancel trip of ${chairName(trip.chair_id)} to ${destinationName(trip)}`);
      cancel.addEventListener('click', () => act(cancel, `trips/${trip.id}/cancel`, null, (t) => (
        `${chairName(t.chair_id)}'s trip to ${destinationName(t)} is ${tripStatusInfo(t).label}.`)));
      actions.append(cancel);
    }
    item.append(actions);
    return item;
  }

  function updateTripItem(item, trip) {
    item.dataset.status = trip.status;
    item.querySelector('.trip-body').replaceChildren(...tripSummary(trip));
    const cancel = item.querySelector('.action-cancel');
    if (cancel) cancel.hidden = !ACTIVE.has(trip.status);
    item.querySelector('.action-report').hidden = trip.status === 'queued';
  }

  // What became of an occurrence, or what is planned, in a few words.
  function occurrenceOutcome(item) {
    const trip = item.trip_id !== null ? state.trips.get(item.trip_id) : null;
    const tripStatus = (trip && trip.status) || item.trip_status;
    switch (item.outcome) {
      case 'planned':
        return {
          tone: 'plan', icon: '◷',
          text: item.mode === 'arrive_by' ? `to arrive ${fmtClock(item.scheduled_at, { seconds: false })}; sets off about ${fmtClock(item.expected_departure, { seconds: false })}` : 'planned',
        };
      case 'pending':
        return { tone: 'busy', icon: '◔', text: 'due now' };
      case 'waiting':
        return { tone: 'warn', icon: '◔', text: `waiting: ${Words.say('outcome', item.detail, { code: item.reason, name: knownName }).text}` };
      case 'skipped':
        return { tone: 'warn', icon: '⊘', text: item.reason && item.reason !== 'skipped'
          ? `skipped: ${Words.say('outcome', item.detail, { code: item.reason, name: knownName }).text}` : 'skipped' };
      case 'missed':
        return { tone: 'stop', icon: '✗', text: `missed: ${Words.say('outcome', item.detail, { code: item.reason, name: knownName }).text}` };
      case 'trip': {
        const info = Words.tripStatus(tripStatus);
        const reason = (trip && trip.reason) || item.trip_reason;
        const finished = (trip && trip.finished_at) || item.trip_finished_at;
        let text = info.label;
        if (finished) text += ` ${fmtClock(finished, { seconds: false })}`;
        if (reason && tripStatus !== 'succeeded') {
          text += `: ${words('reason', reason, { chair_id: item.chair_id, destination: { name: item.destination } }).text}`;
        }
        return { tone: info.tone, icon: info.icon, text };
      }
      default:
        return { tone: 'plan', icon: '◷', text: item.outcome || '' };
    }
  }

  function renderAgenda() {
    const block = $('upcoming-block');
    block.hidden = !state.agenda.available;
    if (!state.agenda.available) return;
    $('upcoming-title').textContent = state.agenda.date ? `Today, ${fmtDay(state.agenda.date)}` : 'Today';
    const onPlan = new Set(chairsOnPlan().map((c) => c.id));
    const items = state.agenda.items.filter((item) => !onPlan.size || onPlan.has(item.chair_id));
    $('upcoming-empty').hidden = items.length > 0;
    syncList($('upcoming-list'), items, (item) => `${item.routine_id}@${item.scheduled_at}#${item.occurrence_id ?? ''}`,
      createAgendaItem,
      (node, item) => {
        const outcome = occurrenceOutcome(item);
        node.dataset.outcome = item.outcome;
        node.dataset.routineId = String(item.routine_id);
        node.dataset.tripId = item.trip_id !== null ? String(item.trip_id) : '';
        const line = el('p', { className: 'trip-line' });
        line.append(el('span', { className: 'pill tone-plan agenda-time' }, el('span', { 'aria-hidden': 'true', text: '◷' }),
          ` ${fmtClock(item.scheduled_at, { seconds: false })}`));
        const name = item.label || `Routine to ${item.destination}`;
        line.append(` ${name}: ${chairName(item.chair_id)} → ${item.destination}${item.manual ? ' (run now by hand)' : ''}`);
        const result = el('p', { className: 'trip-meta agenda-outcome' });
        result.append(el('span', { className: `pill tone-${outcome.tone}` }, el('span', { 'aria-hidden': 'true', text: outcome.icon }), ` ${outcome.text}`));
        node.querySelector('.trip-body').replaceChildren(line, result);
        const skip = node.querySelector('.action-skip');
        if (skip) {
          skip.hidden = item.outcome !== 'planned';
          skip.setAttribute('aria-label', `Skip ${name} at ${fmtClock(item.scheduled_at, { seconds: false })}`);
          skip.onclick = () => skipOccurrence(skip, item.routine_id, item.scheduled_at, name);
        }
      });
  }

  function createAgendaItem() {
    const node = el('li', { className: 'trip-item agenda-item' }, el('div', { className: 'trip-body' }));
    if (state.role === 'caregiver') {
      node.append(el('div', { className: 'actions' },
        el('button', { type: 'button', className: 'secondary action-skip', text: 'Skip' })));
    }
    return node;
  }

  // ----- routines: listed with what they do next; made, paused, skipped, run and deleted here -------

  const WEEKDAY_NAMES = { mon: 'Mon', tue: 'Tue', wed: 'Wed', thu: 'Thu', fri: 'Fri', sat: 'Sat', sun: 'Sun' };

  // The local date 'YYYY-MM-DD' and time 'HH:MM' of an instant in a zone (a routine's, or the home's).
  function partsIn(value, zone) {
    const options = { year: 'numeric', month: '2-digit', day: '2-digit', hour: '2-digit', minute: '2-digit', hourCycle: 'h23' };
    if (zone) options.timeZone = zone;
    const parts = Object.fromEntries(new Intl.DateTimeFormat('en-GB', options).formatToParts(new Date(value))
      .map((part) => [part.type, part.value]));
    return { date: `${parts.year}-${parts.month}-${parts.day}`, time: `${parts.hour}:${parts.minute}` };
  }

  // "today", "tomorrow" or "Friday 25 December" (the home's days).
  function dayWords(value) {
    const { date } = partsIn(value, state.timezone);
    const today = state.agenda.date || partsIn(new Date(), state.timezone).date;
    if (date === today) return 'today';
    const next = new Date(`${today}T12:00:00Z`);
    next.setUTCDate(next.getUTCDate() + 1);
    if (date === next.toISOString().slice(0, 10)) return 'tomorrow';
    return fmtDay(date);
  }

  function routineLabel(routine) {
    return routine.label || `Routine to ${routine.destination}`;
  }

  function scheduleWords(routine) {
    const schedule = routine.schedule || {};
    const verb = routine.mode === 'depart_at' ? 'setting off at' : 'there by';
    if (schedule.at) return `once, ${dayWords(schedule.at)}, ${verb} ${fmtClock(schedule.at, { seconds: false })}`;
    if (schedule.times) {
      const days = schedule.days && schedule.days.length < 7
        ? schedule.days.map((day) => WEEKDAY_NAMES[day] || day).join(', ') : 'every day';
      return `${days}, ${verb} ${schedule.times.join(', ')}`;
    }
    if (schedule.cron) return `on a timetable (${schedule.cron}), ${verb} its times`;
    return '';
  }

  function nextWords(routine) {
    if (!routine.enabled) return 'Paused: it does not run until it is resumed.';
    if (!routine.next_run_at) return 'It has no more runs.';
    const at = `${dayWords(routine.next_run_at)} at ${fmtClock(routine.next_run_at, { seconds: false })}`;
    const leaves = routine.mode === 'arrive_by' && routine.expected_departure
      ? `, setting off about ${fmtClock(routine.expected_departure, { seconds: false })}` : '';
    return `Next: ${at}${leaves}.`;
  }

  async function refreshRoutines() {
    state.routines.fetchedAt = Date.now();
    try {
      const items = await api('routines');
      state.routines.available = true;
      state.routines.items = Array.isArray(items) ? items : [];
    } catch (failure) {
      if (failure instanceof ApiError && failure.status === 404) {
        state.routines.available = false;
        state.routines.items = [];
      } else {
        throw failure;
      }
    }
  }

  function createRoutineItem(routine) {
    const node = el('li', { className: 'trip-item routine-item', 'data-routine-id': routine.id });
    node.append(el('div', { className: 'trip-body' },
      el('p', { className: 'trip-line routine-name' }), el('p', { className: 'trip-meta routine-schedule' }),
      el('p', { className: 'trip-meta routine-next' }), el('p', { className: 'trip-reason routine-problem' })));
    if (state.role === 'caregiver') {
      const pause = el('button', { type: 'button', className: 'secondary action-pause' });
      const skip = el('button', { type: 'button', className: 'secondary action-skip-next', text: 'Skip next' });
      const run = el('button', { type: 'button', className: 'action-run', text: 'Run now' });
      const remove = el('button', { type: 'button', className: 'secondary action-delete', text: 'Delete' });
      const edit = el('button', { type: 'button', className: 'secondary action-edit', text: 'Edit' });
      const id = routine.id;
      edit.addEventListener('click', () => editRoutine(id));
      pause.addEventListener('click', () => pauseRoutine(pause, id));
      skip.addEventListener('click', () => {
        const current = state.routines.items.find((r) => r.id === id);
        if (current && current.next_run_at) skipOccurrence(skip, id, current.next_run_at, routineLabel(current));
      });
      run.addEventListener('click', () => runRoutine(run, id));
      remove.addEventListener('click', () => deleteRoutine(remove, id));
      node.append(el('div', { className: 'actions' }, edit, pause, skip, run, remove));
    }
    return node;
  }

  function updateRoutineItem(node, routine) {
    const name = routineLabel(routine);
    node.dataset.enabled = String(routine.enabled);
    node.querySelector('.routine-name').textContent = `${name}: ${chairName(routine.chair_id)} → ${routine.destination}`;
    node.querySelector('.routine-schedule').textContent = sentenceCase(scheduleWords(routine));
    node.querySelector('.routine-next').textContent = nextWords(routine);
    const problem = node.querySelector('.routine-problem');
    problem.hidden = !routine.eta_problem;
    problem.textContent = routine.eta_problem
      ? `It may not get there: ${words('reason', `no route: ${routine.eta_problem}`, { chair_id: routine.chair_id, destination: { name: routine.destination } }).text}`
      : '';
    const pause = node.querySelector('.action-pause');
    if (!pause) return;
    pause.textContent = routine.enabled ? 'Pause' : 'Resume';
    pause.setAttribute('aria-label', `${routine.enabled ? 'Pause' : 'Resume'} ${name}`);
    node.querySelector('.action-skip-next').hidden = !(routine.enabled && routine.next_run_at);
    node.querySelector('.action-skip-next').setAttribute('aria-label', `Skip the next run of ${name}`);
    node.querySelector('.action-run').setAttribute('aria-label', `Run ${name} now`);
    node.querySelector('.action-edit').setAttribute('aria-label', `Edit ${name}`);
    const remove = node.querySelector('.action-delete');
    if (!remove.dataset.armed) remove.setAttribute('aria-label', `Delete ${name}`);
  }

  function sentenceCase(text) {
    return text ? text.charAt(0).toUpperCase() + text.slice(1) : text;
  }

  function renderRoutines() {
    const panel = $('routines-panel');
    panel.hidden = !state.routines.available;
    if (!state.routines.available) return;
    const onPlan = new Set(chairsOnPlan().map((c) => c.id));
    const routines = state.routines.items.filter((r) => onPlan.has(r.chair_id)).sort((a, b) => (
      String(a.next_run_at || '~').localeCompare(String(b.next_run_at || '~')) || a.id - b.id));
    $('routines-empty').hidden = routines.length > 0;
    syncList($('routine-list'), routines, (r) => r.id, createRoutineItem, updateRoutineItem);
    renderRoutineForm();
  }

  function fillSelect(select, options, signature) {
    if (select.dataset.signature === signature) return;
    const previous = select.value;
    select.replaceChildren(...options.map(([value, text]) => el('option', { value, text })));
    if (options.some(([value]) => String(value) === previous)) select.value = previous;
    select.dataset.signature = signature;
  }

  function renderRoutineForm() {
    const form = $('routine-new');
    form.hidden = state.role !== 'caregiver';
    if (form.hidden) return;
    const chairs = chairsOnPlan();
    fillSelect($('routine-chair'), chairs.map((c) => [c.id, c.name]), chairs.map((c) => `${c.id}:${c.name}`).join('|'));
    const destinations = (state.plan && state.plan.destinations) || [];
    fillSelect($('routine-destination'), destinations.map((d) => [d.name, d.name]),
      `${state.planId}:${destinations.map((d) => d.name).join('|')}`);
  }

  function showRoutineKind() {
    const kind = document.querySelector('input[name="routine-kind"]:checked').value;
    $('routine-time-field').hidden = kind === 'once';
    $('routine-days').hidden = kind !== 'days';
    $('routine-at-field').hidden = kind !== 'once';
  }

  function routineChanged(message, tone = 'ok', where = $('routine-feedback')) {
    where.dataset.tone = tone;
    where.textContent = message;
    state.routines.fetchedAt = 0; // the list, the agenda and alerts again, at once
    state.agenda.fetchedAt = 0;
    state.alerts.fetchedAt = 0;
    pollNow();
  }

  function routineFailed(failure, what, where = $('routine-feedback')) {
    where.dataset.tone = 'error';
    where.textContent = `${what}: ${refusal(failure).text}`;
    if (failure instanceof ApiError && failure.status === 401) signOut('The service no longer accepts this key.');
  }

  // The service's answer replaces the routine shown, at once.
  function storeRoutine(routine) {
    const items = state.routines.items.filter((r) => r.id !== routine.id);
    items.push(routine);
    state.routines.items = items;
    renderRoutines();
  }

  // Editing fills the form with the routine and saves with PATCH; the same checks and words as making one.
  function editRoutine(routineId) {
    const routine = state.routines.items.find((r) => r.id === routineId);
    if (!routine) return;
    const feedback = $('routine-form-feedback');
    const schedule = routine.schedule || {};
    if (schedule.cron || (schedule.times && schedule.times.length > 1)) {
      feedback.dataset.tone = 'error';
      feedback.textContent = `${routineLabel(routine)} runs on a schedule this page cannot show (${schedule.cron ? 'a cron line' : 'several times a day'}); change it through the API.`;
      $('routine-new').open = true;
      return;
    }
    state.editingRoutine = routineId;
    $('routine-new').open = true;
    $('routine-form-title').textContent = `Edit ${routineLabel(routine)}`;
    $('routine-create').textContent = 'Save the changes';
    $('routine-edit-cancel').hidden = false;
    $('routine-label').value = routine.label || '';
    $('routine-chair').value = String(routine.chair_id);
    $('routine-destination').value = routine.destination;
    const kind = schedule.at ? 'once' : schedule.days ? 'days' : 'daily';
    $(`routine-kind-${kind}`).checked = true;
    showRoutineKind();
    if (schedule.at) {
      const { date, time } = partsIn(schedule.at, routine.timezone || state.timezone);
      $('routine-at').value = `${date}T${time}`;
    } else {
      $('routine-time').value = schedule.times[0];
    }
    for (const input of document.querySelectorAll('#routine-days input')) {
      input.checked = Boolean(schedule.days && schedule.days.includes(input.value));
    }
    $(routine.mode === 'depart_at' ? 'routine-mode-depart' : 'routine-mode-arrive').checked = true;
    feedback.dataset.tone = 'ok';
    feedback.textContent = `Change what you want, then save. It runs as before until then.`;
    $('routine-label').focus();
  }

  function stopEditing() {
    state.editingRoutine = null;
    $('routine-form-title').textContent = 'New routine';
    $('routine-create').textContent = 'Create the routine';
    $('routine-edit-cancel').hidden = true;
    $('routine-label').value = '';
  }

  async function createRoutine(event) {
    event.preventDefault();
    const feedback = $('routine-form-feedback');
    const kind = document.querySelector('input[name="routine-kind"]:checked').value;
    const mode = document.querySelector('input[name="routine-mode"]:checked').value;
    const time = $('routine-time').value;
    const days = Array.from(document.querySelectorAll('#routine-days input:checked')).map((input) => input.value);
    const at = $('routine-at').value;
    let problem = null;
    if (kind !== 'once' && !time) problem = 'Choose a time.';
    else if (kind === 'days' && !days.length) problem = 'Choose at least one day.';
    else if (kind === 'once' && !at) problem = 'Choose the date and time.';
    else if (!$('routine-chair').value || !$('routine-destination').value) problem = 'Choose a chair and a destination.';
    if (problem) {
      feedback.dataset.tone = 'error';
      feedback.textContent = problem;
      return;
    }
    // Times are the home's wall-clock times: the service reads them in its time zone (no offset is sent).
    const schedule = kind === 'once' ? { at } : kind === 'days' ? { times: [time], days } : { times: [time] };
    const body = { chair_id: Number($('routine-chair').value), destination: $('routine-destination').value, schedule, mode };
    const label = $('routine-label').value.trim();
    const editing = state.editingRoutine;
    if (label) body.label = label;
    else if (editing) body.label = null; // cleared on the page: cleared in the routine
    const button = $('routine-create');
    button.disabled = true;
    try {
      const routine = editing
        ? await api(`routines/${editing}`, { method: 'PATCH', body })
        : await api('routines', { method: 'POST', body });
      storeRoutine(routine);
      const note = routine.note ? ` ${routine.note}` : '';
      const done = editing ? 'is changed' : 'is stored';
      routineChanged(`${routineLabel(routine)} ${done}: ${scheduleWords(routine)}. ${nextWords(routine)}${note}`, 'ok', feedback);
      if (editing) stopEditing();
      $('routine-label').value = '';
    } catch (failure) {
      routineFailed(failure, editing ? 'Not changed' : 'Not stored', feedback);
    } finally {
      button.disabled = document.body.dataset.connection === 'down';
    }
  }

  async function pauseRoutine(button, routineId) {
    const routine = state.routines.items.find((r) => r.id === routineId);
    if (!routine) return;
    button.disabled = true;
    try {
      const answer = await api(`routines/${routineId}`, { method: 'PATCH', body: { enabled: !routine.enabled } });
      storeRoutine(answer);
      routineChanged(answer.enabled ? `${routineLabel(answer)} runs again. ${nextWords(answer)}`
        : `${routineLabel(answer)} is paused: it does not run until it is resumed.`);
    } catch (failure) {
      routineFailed(failure, `${routineLabel(routine)} was not changed`);
    } finally {
      button.disabled = document.body.dataset.connection === 'down';
    }
  }

  async function skipOccurrence(button, routineId, scheduledAt, name) {
    const routine = state.routines.items.find((r) => r.id === routineId);
    const { date, time } = partsIn(scheduledAt, (routine && routine.timezone) || state.timezone);
    button.disabled = true;
    try {
      const answer = await api(`routines/${routineId}/skip`, { method: 'POST', body: { date, time } });
      const skipped = (answer.skipped || []).map((at) => fmtClock(at, { seconds: false })).join(', ');
      routineChanged(`${name} ${dayWords(scheduledAt)} at ${skipped || time} is skipped.`);
    } catch (failure) {
      routineFailed(failure, `${name} was not skipped`);
    } finally {
      button.disabled = document.body.dataset.connection === 'down';
    }
  }

  async function runRoutine(button, routineId) {
    const routine = state.routines.items.find((r) => r.id === routineId);
    if (!routine) return;
    button.disabled = true;
    try {
      const answer = await api(`routines/${routineId}/run`, { method: 'POST' });
      routineChanged(`${routineLabel(routine)} started now: ${chairName(routine.chair_id)} is getting ready to go to ${routine.destination}.`);
      state.sent = { tripId: answer.trip_id, chairId: routine.chair_id };
    } catch (failure) {
      routineFailed(failure, `${routineLabel(routine)} did not start`);
    } finally {
      button.disabled = document.body.dataset.connection === 'down';
    }
  }

  // Two taps: the first asks, the second (within a few seconds) deletes.
  async function deleteRoutine(button, routineId) {
    const routine = state.routines.items.find((r) => r.id === routineId);
    if (!routine) return;
    if (!button.dataset.armed) {
      button.dataset.armed = '1';
      button.textContent = 'Tap again to delete';
      button.setAttribute('aria-label', `Tap again to delete ${routineLabel(routine)}`);
      setTimeout(() => {
        delete button.dataset.armed;
        button.textContent = 'Delete';
        button.setAttribute('aria-label', `Delete ${routineLabel(routine)}`);
      }, DELETE_CONFIRM_MS);
      return;
    }
    button.disabled = true;
    try {
      await api(`routines/${routineId}`, { method: 'DELETE' });
      state.routines.items = state.routines.items.filter((r) => r.id !== routineId);
      renderRoutines();
      routineChanged(`${routineLabel(routine)} is deleted; what it did today stays in the agenda.`);
    } catch (failure) {
      routineFailed(failure, `${routineLabel(routine)} was not deleted`);
    } finally {
      button.disabled = document.body.dataset.connection === 'down';
    }
  }

  // ----- rendering: what needs a person ------------------------------------------------------------

  // Open and acknowledged alerts (every floor: a caregiver must hear of a chair stopped upstairs too), then
  // this floor's stopped or unreachable chairs and waiting trips that no alert speaks for yet.
  function attentionItems() {
    const items = [];
    const chairsWithAlert = new Set();
    const tripsWithAlert = new Set();
    for (const alert of state.alerts.items) {
      const open = alert.state === 'open';
      items.push({
        key: `alert-${alert.id}`, kind: 'alert', alert, severity: alert.severity,
        rank: (open ? 0 : 10) + (SEVERITY_RANK[alert.severity] ?? 3), at: alert.raised_at,
      });
      if (alert.chair_id !== null) chairsWithAlert.add(alert.chair_id);
      if (alert.trip_id !== null) tripsWithAlert.add(alert.trip_id);
    }
    for (const chair of chairsOnPlan()) {
      if (chairsWithAlert.has(chair.id)) continue;
      if (chair.status === 'stopped') {
        items.push({ key: `stopped-${chair.id}`, kind: 'stopped', chair, severity: 'critical', rank: 1, at: chair.updated_at });
      } else if (chair.status === 'offline' || linkOf(chair).kind === 'down') {
        items.push({ key: `offline-${chair.id}`, kind: 'offline', chair, severity: 'warning', rank: 2, at: chair.updated_at });
      }
    }
    for (const trip of tripsOnPlan()) {
      if (!ACTIVE.has(trip.status) || !trip.waiting_for || tripsWithAlert.has(trip.id)) continue;
      items.push({ key: `waiting-${trip.id}`, kind: 'waiting', trip, severity: 'info', rank: 20, at: trip.created_at });
    }
    // Most urgent first; among equals the newest first.
    return items.sort((a, b) => a.rank - b.rank || String(b.at).localeCompare(String(a.at)));
  }

  function createAttentionItem(item) {
    const node = el('li', { className: 'attention-item' });
    const body = el('div', { className: 'attention-body' },
      el('p', { className: 'attention-title' }), el('p', { className: 'attention-message' }),
      el('p', { className: 'attention-meta' }));
    const actions = el('div', { className: 'attention-actions' });
    if (state.role === 'caregiver') {
      if (item.kind === 'alert') {
        const acknowledge = el('button', { type: 'button', className: 'attend action-acknowledge', text: 'Acknowledge' });
        acknowledge.addEventListener('click', () => acknowledgeAlert(acknowledge, Number(node.dataset.alertId)));
        actions.append(acknowledge);
      }
      if (item.kind === 'alert' || item.kind === 'stopped') {
        const release = el('button', { type: 'button', className: 'secondary action-release', text: 'Release' });
        release.addEventListener('click', () => releaseChair(release, Number(node.dataset.chairId), $('attention-feedback')));
        actions.append(release);
      }
    }
    node.append(body, actions);
    body.querySelector('.attention-message').addEventListener('click', () => node.classList.toggle('expanded'));
    return node;
  }

  function updateAttentionItem(node, item) {
    const title = node.querySelector('.attention-title');
    const message = node.querySelector('.attention-message');
    const meta = node.querySelector('.attention-meta');
    node.dataset.kind = item.kind;
    node.dataset.severity = item.severity;
    let chair = null;
    if (item.kind === 'alert') {
      const { alert } = item;
      node.dataset.alertId = String(alert.id);
      node.dataset.state = alert.state;
      chair = alert.chair_id !== null ? state.chairs.find((c) => c.id === alert.chair_id) || null : null;
      title.textContent = `${severityWord(alert.severity)}: ${alert.title}`;
      message.textContent = alert.message;
      const when = [`raised ${fmtClock(alert.raised_at, { seconds: false })}`];
      if (alert.escalated) when.push('nobody had acknowledged it in time');
      if (alert.acknowledged_at) when.push(`acknowledged ${fmtClock(alert.acknowledged_at, { seconds: false })}`);
      meta.textContent = when.join(' · ');
      const acknowledge = node.querySelector('.action-acknowledge');
      if (acknowledge) {
        acknowledge.hidden = alert.state !== 'open';
        acknowledge.setAttribute('aria-label', `Acknowledge: ${alert.title}`);
      }
    } else if (item.kind === 'stopped' || item.kind === 'offline') {
      chair = item.chair;
      node.dataset.state = item.kind;
      title.textContent = item.kind === 'stopped' ? `${chair.name} is stopped` : `${chair.name} cannot be reached`;
      message.textContent = item.kind === 'stopped'
        ? stoppedMessage(chair)
        : chair.status_reason ? words('reason', chair.status_reason, { chair_id: chair.id }).text
          : `${linkOf(chair).text}. It cannot be sent until the service can reach it.`;
      meta.textContent = `since ${fmtClock(chair.updated_at, { seconds: false })}`;
    } else {
      const { trip } = item;
      node.dataset.state = 'waiting';
      title.textContent = `${chairName(trip.chair_id)} is waiting`;
      message.textContent = words('waiting', trip.waiting_for, trip).text;
      meta.textContent = `on the way to ${destinationName(trip)}`;
    }
    node.dataset.chairId = chair ? String(chair.id) : '';
    const release = node.querySelector('.action-release');
    if (release) {
      release.hidden = !(chair && chair.status === 'stopped');
      if (chair) release.setAttribute('aria-label', `Release ${chair.name}`);
    }
  }

  function stoppedMessage(chair) {
    const why = chair.status_reason ? words('reason', chair.status_reason, { chair_id: chair.id }).text : '';
    return /rider/.test(why) ? why : `${why ? `${why} ` : ''}Check on the rider, then release the chair.`;
  }

  // A routine as people know it: its label, else where it goes.
  function routineName(routineId) {
    const routine = ((state.routines && state.routines.items) || []).find((r) => r.id === routineId);
    if (routine) return routineLabel(routine);
    const item = state.agenda.items.find((i) => i.routine_id === routineId);
    if (item) return item.label || `Routine to ${item.destination}`;
    return 'a routine';
  }

  function severityWord(severity) {
    return { critical: 'Urgent', warning: 'Warning', info: 'Note' }[severity] || 'Note';
  }

  function renderAttention() {
    const items = attentionItems();
    syncList($('attention-list'), items, (item) => item.key, createAttentionItem, updateAttentionItem);
    $('attention-empty').hidden = items.length > 0;
    $('attention-count').textContent = items.length ? String(items.length) : '';
    const open = items.filter((item) => item.kind !== 'alert' || item.alert.state === 'open');
    const level = open.some((item) => item.severity === 'critical') ? 'critical'
      : open.some((item) => item.severity === 'warning') ? 'warning' : '';
    $('attention').dataset.level = level;
  }

  // ----- rendering: the send form ------------------------------------------------------------------

  function renderSendForm() {
    if (state.role !== 'caregiver') return;
    const chairSelect = $('send-chair');
    const destinationSelect = $('send-destination');
    const chairs = chairsOnPlan();
    // Only a chair that can set off now is offered: idle, and (bridged) with a working link.
    const why = (c) => (c.status === 'idle' && linkOf(c).kind === 'down' ? 'link down'
      : Words.chairStatus(c.status).label);
    const chairSignature = chairs.map((c) => `${c.id}:${c.name}:${why(c)}`).join('|');
    if (chairSelect.dataset.signature !== chairSignature) {
      const previous = chairSelect.value;
      chairSelect.replaceChildren(
        ...chairs.map((c) => el('option', { value: c.id, disabled: !sendable(c), text: `${c.name} (${why(c)})` })),
      );
      const keep = chairs.find((c) => String(c.id) === previous && sendable(c));
      const firstIdle = chairs.find((c) => sendable(c));
      chairSelect.value = keep ? previous : firstIdle ? String(firstIdle.id) : '';
      chairSelect.dataset.signature = chairSignature;
    }
    const destinations = (state.plan && state.plan.destinations) || [];
    const destinationSignature = `${state.planId}:${destinations.map((d) => d.name).join('|')}`;
    if (destinationSelect.dataset.signature !== destinationSignature) {
      const previous = destinationSelect.value;
      destinationSelect.replaceChildren(...destinations.map((d) => el('option', { value: d.name, text: d.name })));
      if (destinations.some((d) => d.name === previous)) destinationSelect.value = previous;
      destinationSelect.dataset.signature = destinationSignature;
    }
    $('send-button').disabled = !chairs.some((c) => sendable(c));
    renderSentTrip();
  }

  // The message under the form follows the trip it sent, as the service reports it: accepted, checking
  // the route, on its way, arrived — or that it did not go, and why.
  function renderSentTrip() {
    const sent = state.sent;
    if (!sent) return;
    const trip = state.trips.get(sent.tripId);
    if (!trip) return; // not on this floor's list (yet): the last message stands
    const feedback = $('send-feedback');
    const who = chairName(trip.chair_id);
    const where = destinationName(trip);
    let tone = 'ok';
    let text;
    switch (trip.status) {
      case 'queued':
        tone = 'pending';
        text = trip.waiting_for ? `${who} is waiting to leave for ${where}. ${words('waiting', trip.waiting_for, trip).text}`
          : `${who} is getting ready to go to ${where} (checking the way).`;
        break;
      case 'running':
        text = `${who} is on its way to ${where}.`;
        break;
      case 'succeeded':
        text = `${who} arrived at ${where}.`;
        break;
      default:
        tone = 'error';
        text = `${who} did not get to ${where}. ${trip.reason ? words('reason', trip.reason, trip).text : tripStatusInfo(trip).label}`;
    }
    if (feedback.textContent !== text) feedback.textContent = text;
    feedback.dataset.tone = tone;
  }

  function render() {
    if (!state.plan) {
      $('map-desc').textContent = 'No floor plan is stored yet.';
      $('floor-title').textContent = 'Floor plan';
      return;
    }
    if (!state.bounds || outOfBounds(state.bounds) || $('map').clientWidth !== state.mapWidth) renderStaticMap();
    renderDynamicMap();
    const chairs = chairsOnPlan();
    $('chairs-empty').hidden = chairs.length > 0;
    syncList($('chair-list'), chairs, (c) => c.id, createChairCard, updateChairCard);

    const trips = tripsOnPlan().sort((a, b) => b.id - a.id);
    const running = trips.filter((t) => ACTIVE.has(t.status));
    const recent = trips.filter((t) => !ACTIVE.has(t.status)).slice(0, RECENT_COUNT);
    $('running-empty').hidden = running.length > 0;
    $('recent-empty').hidden = recent.length > 0;
    syncList($('running-list'), running, (t) => t.id, createTripItem, updateTripItem);
    syncList($('recent-list'), recent, (t) => t.id, createTripItem, updateTripItem);
    renderAgenda();
    renderRoutines();
    renderSendForm();
    renderAttention();
  }

  // ----- actions -----------------------------------------------------------------------------------

  async function act(button, path, body, describe, feedback = $('action-feedback')) {
    button.disabled = true;
    try {
      const result = await api(path, { method: 'POST', body: body === null ? undefined : body });
      feedback.dataset.tone = 'ok';
      feedback.textContent = describe(result);
    } catch (failure) {
      feedback.dataset.tone = 'error';
      feedback.textContent = `Not done: ${refusal(failure).text}`;
      if (failure instanceof ApiError && failure.status === 401) signOut('The service no longer accepts this key.');
    } finally {
      button.disabled = false;
      state.alerts.fetchedAt = 0; // an action may raise or clear an alert: ask at once
      pollNow();
    }
  }

  async function acknowledgeAlert(button, alertId) {
    const feedback = $('attention-feedback');
    button.disabled = true;
    try {
      const answer = await api(`alerts/${alertId}/acknowledge`, { method: 'POST' });
      // What the service answered, at once: the alert as it now stands.
      state.alerts.items = state.alerts.items.map((alert) => (alert.id === answer.id ? answer : alert));
      Alarm.update(state.alerts.items);
      feedback.dataset.tone = 'ok';
      feedback.textContent = answer.state === 'resolved'
        ? `Acknowledged: ${answer.title} (it had already cleared).`
        : `Acknowledged: ${answer.title}. It stays listed until its cause has cleared.`;
      renderAttention();
    } catch (failure) {
      feedback.dataset.tone = 'error';
      feedback.textContent = `Not acknowledged: ${refusal(failure).text}`;
      if (failure instanceof ApiError && failure.status === 401) signOut('The service no longer accepts this key.');
    } finally {
      button.disabled = false;
      state.alerts.fetchedAt = 0;
      pollNow();
    }
  }

  function releaseChair(button, chairId, feedback) {
    return act(button, `chairs/${chairId}/release`, null, (c) => `${c.name} is released and ready.`, feedback);
  }

  function sendChair(event) {
    event.preventDefault();
    const chairId = Number($('send-chair').value);
    const destination = $('send-destination').value;
    if (!chairId || !destination) {
      const feedback = $('send-feedback');
      feedback.dataset.tone = 'error';
      feedback.textContent = 'Choose an idle chair and a destination.';
      return;
    }
    send(chairId, destination, $('send-wait').checked, $('send-button'));
  }

  // POST /navigate; a refusal is said in plain words, and a taken place offers to wait for it (wait: true).
  async function send(chairId, destination, wait, button) {
    const feedback = $('send-feedback');
    const offer = $('send-wait-offer');
    offer.hidden = true;
    state.waitOffer = null;
    button.disabled = true;
    try {
      const accepted = await api('navigate', { method: 'POST', body: { chair_id: chairId, destination, wait } });
      // Accepted is not on its way: the message follows the trip's status from here (renderSentTrip).
      state.sent = { tripId: accepted.trip_id, chairId };
      feedback.dataset.tone = 'pending';
      feedback.textContent = `${chairName(chairId)} is getting ready to go to ${accepted.destination.name || destination} (checking the way).`;
    } catch (failure) {
      state.sent = null;
      const said = refusal(failure);
      feedback.dataset.tone = 'error';
      feedback.textContent = `${chairName(chairId)} was not sent. ${said.text}`;
      if (said.offer === 'wait' && !wait) {
        state.waitOffer = { chairId, destination };
        offer.setAttribute('aria-label', `Wait for a place at ${destination}, then send ${chairName(chairId)}`);
        offer.hidden = false;
      }
    } finally {
      button.disabled = document.body.dataset.connection === 'down';
      pollNow();
    }
  }


  // ----- trip reports ------------------------------------------------------------------------------

  let reportUrl = null;
  let reportFit = false; // false: the figure at its readable scale (it scrolls); true: fitted to the dialog

  // A plain summary of the trip above the figure, in the dialog's own text (at least 16 px).
  function reportSummary(trip) {
    if (!trip) return '';
    const parts = [`${chairName(trip.chair_id)} to ${destinationName(trip)}: ${tripStatusInfo(trip).label}`];
    if (trip.started_at && trip.finished_at) {
      parts.push(`took ${fmtDuration((new Date(trip.finished_at) - new Date(trip.started_at)) / 1000)}`);
    }
    if (trip.finished_at) parts.push(`ended ${fmtClock(trip.finished_at, { seconds: false })}`);
    let text = `${parts.join(', ')}.`;
    if (trip.reason) text += ` ${words('reason', trip.reason, trip).text}`;
    return text;
  }

  function sizeReportImage() {
    const image = $('report-image');
    if (!image.naturalWidth) return;
    const box = $('report-figure');
    const readable = (MIN_TEXT_PX / (REPORT_SMALLEST_PT * (96 / 72))) * image.naturalWidth;
    const fitted = Math.max(200, box.clientWidth - 2);
    image.style.width = `${Math.round(reportFit ? fitted : Math.max(readable, fitted))}px`;
    const zoom = $('report-zoom');
    zoom.textContent = reportFit ? 'Readable size' : 'Fit to the screen';
    zoom.setAttribute('aria-pressed', String(reportFit));
  }

  // Every alert about a chair or a trip, newest first, resolved ones too: what happened to it, and who saw to it.
  async function openHistory(filter, title) {
    const dialog = $('history-dialog');
    const list = $('history-list');
    const status = $('history-status');
    $('history-title').textContent = title;
    list.replaceChildren();
    status.dataset.tone = 'pending';
    status.textContent = 'Reading the alerts';
    if (!dialog.open) dialog.showModal();
    const query = new URLSearchParams({ state: 'all', limit: String(ALERTS_PAGE), ...filter });
    try {
      const alerts = await api(`alerts?${query}`);
      list.replaceChildren(...alerts.map((alert) => {
        const raised = `${sentenceCase(dayWords(alert.raised_at))} at ${fmtClock(alert.raised_at, { seconds: false })}`;
        const what = alert.resolved_at
          ? `resolved at ${fmtClock(alert.resolved_at, { seconds: false })}${alert.resolution ? `: ${alert.resolution}` : ''}`
          : alert.acknowledged_at ? `acknowledged at ${fmtClock(alert.acknowledged_at, { seconds: false })}, not over yet`
            : 'open: nobody has acknowledged it yet';
        const item = el('li', { 'data-alert-id': alert.id, 'data-state': alert.state, 'data-severity': alert.severity },
          el('p', { className: 'history-title', text: alert.title }),
          el('p', { className: 'history-meta', text: `${raised} · ${Words.severity(alert.severity)} · ${what}` }));
        return item;
      }));
      delete status.dataset.tone;
      status.textContent = alerts.length ? '' : 'No alerts, ever.';
    } catch (failure) {
      status.dataset.tone = 'error';
      status.textContent = failure instanceof ApiError && failure.status === 404
        ? 'This service keeps no alerts.' : `The alerts could not be read: ${refusal(failure).text}`;
    }
  }

  async function openReport(tripId) {
    const dialog = $('report-dialog');
    const image = $('report-image');
    const status = $('report-status');
    const download = $('report-download');
    if (reportUrl) URL.revokeObjectURL(reportUrl);
    reportUrl = null;
    reportFit = false;
    image.hidden = true;
    $('report-tools').hidden = true;
    const trip = state.trips.get(tripId);
    $('report-title').textContent = trip ? `Trip report: ${chairName(trip.chair_id)} to ${destinationName(trip)}` : 'Trip report';
    $('report-summary').textContent = reportSummary(trip);
    status.dataset.tone = 'pending';
    status.textContent = 'Drawing the report (this can take a few seconds)';
    if (!dialog.open) dialog.showModal();
    try {
      const response = await api(`trips/${tripId}/report.svg`, { accept: 'image/svg+xml', timeoutMs: REPORT_TIMEOUT_MS });
      if (!response.ok) throw new ApiError(response.status, `HTTP ${response.status}`);
      reportUrl = URL.createObjectURL(await response.blob());
      image.onload = sizeReportImage;
      image.src = reportUrl;
      image.alt = 'The trip: its way on the floor plan, the controller\'s Lyapunov function, and the wheels\' speeds';
      image.hidden = false;
      download.href = reportUrl;
      download.download = `trip-${tripId}-report.svg`;
      $('report-tools').hidden = false;
      delete status.dataset.tone;
      status.textContent = '';
    } catch (failure) {
      status.dataset.tone = 'error';
      status.textContent = failure instanceof ApiError && failure.status === 404
        ? 'No report for this trip (the service may not offer reports).'
        : `The report could not be drawn: ${refusal(failure).text}`;
    }
  }

  // ----- start-up ----------------------------------------------------------------------------------

  function start() {
    $('sign-in-form').addEventListener('submit', (event) => {
      event.preventDefault();
      const key = $('api-key').value.trim();
      if (!key) {
        $('sign-in-error').textContent = 'Enter your API key.';
        return;
      }
      const button = $('sign-in-button');
      button.disabled = true;
      signIn(key).finally(() => {
        button.disabled = false;
      });
    });
    $('sign-out').addEventListener('click', () => signOut('Signed out.'));
    $('alarm-mute').addEventListener('click', Alarm.toggleMute);
    // Sound is allowed once a person has touched the page: the sign-in itself, at the latest.
    for (const kind of ['pointerdown', 'keydown']) document.addEventListener(kind, Alarm.unlock, { passive: true });
    Alarm.show();
    $('send-form').addEventListener('submit', sendChair);
    $('routine-form').addEventListener('submit', createRoutine);
    $('routine-edit-cancel').addEventListener('click', () => {
      stopEditing();
      $('routine-form-feedback').textContent = '';
    });
    for (const radio of document.querySelectorAll('input[name="routine-kind"]')) radio.addEventListener('change', showRoutineKind);
    $('send-wait-offer').addEventListener('click', () => {
      if (state.waitOffer) send(state.waitOffer.chairId, state.waitOffer.destination, true, $('send-wait-offer'));
    });
    $('plan-picker').addEventListener('change', (event) => {
      state.planId = Number(event.target.value);
      sessionStorage.setItem(PLAN_STORAGE, String(state.planId));
      state.plansFetchedAt = 0; // load the newly chosen plan on the next refresh
      state.plan = null;
      state.bounds = null;
      $('send-chair').dataset.signature = '';
      pollNow();
    });
    $('report-close').addEventListener('click', () => $('report-dialog').close());
    $('history-close').addEventListener('click', () => $('history-dialog').close());
    $('report-zoom').addEventListener('click', () => {
      reportFit = !reportFit;
      sizeReportImage();
    });
    window.addEventListener('resize', sizeReportImage);
    document.addEventListener('visibilitychange', () => {
      if (!document.hidden && state.key) pollNow();
    });
    setInterval(() => {
      if (state.key) renderClock(); // the header's clock goes on while the service is out of reach too
    }, 10000);
    const remembered = sessionStorage.getItem(KEY_STORAGE);
    if (remembered) signIn(remembered, { remembered: true });
    else showSignIn();
  }

  start();
})();
