; The robot's skills as symbolic actions, for every scene: different observed states give different plans.
;
; Arms and hands are one thing here: the twin names a hand after its arm (bound(bottle, right)).
; Facts the twin observes: bound, on, connected, estop. Facts the planner derives before each solve:
; free (no object bound to the hand), at_home (the arm's joints at its home pose) and reachable
; (IK solves the arm's poses for a thing: grasp, place, pour or handover; services/planner/domain/places.toml).
; Predicates and action names use underscores: they become Fact.predicate / Action.name unchanged.

(define (domain manipulation)
  (:requirements :strips :typing :negative-preconditions)

  (:types
    arm location - object
    item zone - location          ; item: a body of the scene; zone: a place in the air (a handover)
    movable surface socket - item ; movable: what a hand can take
    container plug - movable
    receptacle - surface          ; a surface that can be poured into
  )

  (:predicates
    (bound ?o - movable ?a - arm)
    (on ?o - item ?s - surface)
    (connected ?p - plug ?s - socket)
    (estop)
    (free ?a - arm)
    (at_home ?a - arm)
    (reachable ?a - arm ?l - location)
    (poured ?c - container ?r - receptacle)
    (disconnected ?p - plug)
  )

  ; Take an object standing on a surface.
  (:action pick
    :parameters (?a - arm ?o - movable ?s - surface)
    :precondition (and (not (estop)) (free ?a) (on ?o ?s) (reachable ?a ?o))
    :effect (and (bound ?o ?a) (not (free ?a)) (not (on ?o ?s)) (not (at_home ?a))))

  ; Take a plug seated in its socket (it is on nothing).
  (:action grasp
    :parameters (?a - arm ?p - plug ?s - socket)
    :precondition (and (not (estop)) (free ?a) (connected ?p ?s) (reachable ?a ?p))
    :effect (and (bound ?p ?a) (not (free ?a)) (not (at_home ?a))))

  ; Set a held object down on a surface.
  (:action place
    :parameters (?a - arm ?o - movable ?s - surface)
    :precondition (and (not (estop)) (bound ?o ?a) (reachable ?a ?s))
    :effect (and (on ?o ?s) (free ?a) (not (bound ?o ?a)) (not (at_home ?a))))

  ; Tip a held container over a receptacle; the container stays in the hand.
  (:action pour
    :parameters (?a - arm ?c - container ?r - receptacle)
    :precondition (and (not (estop)) (bound ?c ?a) (reachable ?a ?r))
    :effect (and (poured ?c ?r) (not (at_home ?a))))

  ; Draw a held plug out of its socket.
  (:action pull
    :parameters (?a - arm ?p - plug ?s - socket)
    :precondition (and (not (estop)) (bound ?p ?a) (connected ?p ?s))
    :effect (and (disconnected ?p) (not (connected ?p ?s))))

  ; Pass a held object from one hand to the other, in a zone both arms reach.
  (:action handover
    :parameters (?from - arm ?to - arm ?o - movable ?z - zone)
    :precondition (and (not (estop)) (bound ?o ?from) (free ?to) (reachable ?from ?z) (reachable ?to ?z))
    :effect (and (bound ?o ?to) (not (bound ?o ?from)) (free ?from) (not (free ?to))
                 (not (at_home ?from)) (not (at_home ?to))))

  ; Bring an arm back to its home pose.
  (:action home
    :parameters (?a - arm)
    :precondition (and (not (estop)) (not (at_home ?a)))
    :effect (at_home ?a))
)
