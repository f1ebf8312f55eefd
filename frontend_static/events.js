// One multiplexed Server-Sent Events stream (/api/events) for the whole dashboard: browsers allow six
// connections per origin, so pages subscribe here rather than opening their own.
//
// Reconnection: while the browser retries by itself (readyState CONNECTING) it resends Last-Event-ID and the
// server replays what was missed. If the stream is closed for good (an HTTP error while the server restarts),
// a new EventSource is opened with backoff, resuming with ?last_event_id=. Either way subscribers get a
// {kind: "reconnected"} event once the stream is back, so pages refetch what they show.

import { eventsUrl } from "./api.js";

const EVENT_KINDS = ["status", "metrics", "checkpoint", "resumed", "updated", "deleted"];
const MAX_BACKOFF_MS = 10000;

export class EventStream {
  constructor() {
    this.subscribers = new Set();
    this.stateListeners = new Set();
    this.source = null;
    this.lastEventId = undefined;
    this.state = "connecting"; // connecting | live | reconnecting
    this.wasLive = false;
    this.backoffMs = 1000;
    this.retryTimer = null;
  }

  start() {
    if (this.source) return;
    this.open();
  }

  open() {
    const source = new EventSource(eventsUrl(this.lastEventId));
    this.source = source;
    source.addEventListener("open", () => {
      this.backoffMs = 1000;
      const reconnected = this.wasLive;
      this.wasLive = true;
      this.setState("live");
      if (reconnected) this.emit({ kind: "reconnected", data: {} });
    });
    source.addEventListener("error", () => {
      if (source.readyState === EventSource.CLOSED) {
        this.source = null;
        this.scheduleReopen();
      }
      this.setState(this.wasLive ? "reconnecting" : "connecting");
    });
    for (const kind of EVENT_KINDS) {
      source.addEventListener(kind, (message) => {
        if (message.lastEventId) this.lastEventId = Number(message.lastEventId);
        let data;
        try {
          data = JSON.parse(message.data);
        } catch {
          return;
        }
        this.emit({ kind, data, id: this.lastEventId });
      });
    }
  }

  scheduleReopen() {
    clearTimeout(this.retryTimer);
    this.retryTimer = setTimeout(() => this.open(), this.backoffMs);
    this.backoffMs = Math.min(MAX_BACKOFF_MS, this.backoffMs * 2);
  }

  emit(event) {
    for (const fn of [...this.subscribers]) {
      try {
        fn(event);
      } catch (error) {
        // A page's handler must not stop the others; report it like any uncaught error.
        setTimeout(() => {
          throw error;
        });
      }
    }
  }

  setState(state) {
    if (state === this.state) return;
    this.state = state;
    for (const fn of this.stateListeners) fn(state);
  }

  /** `fn({kind, data, id})` for every event; returns the function that unsubscribes. */
  subscribe(fn) {
    this.subscribers.add(fn);
    return () => this.subscribers.delete(fn);
  }

  /** Resolves once the stream is live (at once if it is): what a page fetched before then may miss events. */
  whenLive() {
    return new Promise((resolve) => {
      const off = this.onState((state) => {
        if (state !== "live") return;
        queueMicrotask(() => off());
        resolve();
      });
    });
  }

  /** `fn(state)` whenever the connection state changes; called once now. */
  onState(fn) {
    this.stateListeners.add(fn);
    fn(this.state);
    return () => this.stateListeners.delete(fn);
  }
}

export const events = new EventStream();
