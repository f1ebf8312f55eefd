-- A run store made by RewardLab before schema migrations (schema_info version 1), dumped by pg_dump --inserts.
-- tests/app/test_migrations.py loads it and checks that start-up upgrades it in place.
--
-- PostgreSQL database dump
--


-- Dumped from database version 15.18 (Debian 15.18-0+deb12u1)
-- Dumped by pg_dump version 15.18 (Debian 15.18-0+deb12u1)

SET statement_timeout = 0;
SET lock_timeout = 0;
SET idle_in_transaction_session_timeout = 0;
SET client_encoding = 'UTF8';
SET standard_conforming_strings = on;
SELECT pg_catalog.set_config('search_path', '', false);
SET check_function_bodies = false;
SET xmloption = content;
SET client_min_messages = warning;
SET row_security = off;

SET default_tablespace = '';

SET default_table_access_method = heap;

--
-- Name: checkpoints; Type: TABLE; Schema: public; Owner: -
--

CREATE TABLE public.checkpoints (
    id integer NOT NULL,
    run_id integer NOT NULL,
    env_steps integer NOT NULL,
    path text NOT NULL,
    created_at timestamp without time zone NOT NULL
);


--
-- Name: checkpoints_id_seq; Type: SEQUENCE; Schema: public; Owner: -
--

CREATE SEQUENCE public.checkpoints_id_seq
    AS integer
    START WITH 1
    INCREMENT BY 1
    NO MINVALUE
    NO MAXVALUE
    CACHE 1;


--
-- Name: checkpoints_id_seq; Type: SEQUENCE OWNED BY; Schema: public; Owner: -
--

ALTER SEQUENCE public.checkpoints_id_seq OWNED BY public.checkpoints.id;


--
-- Name: episode_points; Type: TABLE; Schema: public; Owner: -
--

CREATE TABLE public.episode_points (
    run_id integer NOT NULL,
    number integer NOT NULL,
    env_steps integer NOT NULL,
    episode_return double precision NOT NULL,
    length integer NOT NULL
);


--
-- Name: metric_keys; Type: TABLE; Schema: public; Owner: -
--

CREATE TABLE public.metric_keys (
    id integer NOT NULL,
    name character varying(160) NOT NULL
);


--
-- Name: metric_keys_id_seq; Type: SEQUENCE; Schema: public; Owner: -
--

CREATE SEQUENCE public.metric_keys_id_seq
    AS integer
    START WITH 1
    INCREMENT BY 1
    NO MINVALUE
    NO MAXVALUE
    CACHE 1;


--
-- Name: metric_keys_id_seq; Type: SEQUENCE OWNED BY; Schema: public; Owner: -
--

ALTER SEQUENCE public.metric_keys_id_seq OWNED BY public.metric_keys.id;


--
-- Name: metric_points; Type: TABLE; Schema: public; Owner: -
--

CREATE TABLE public.metric_points (
    run_id integer NOT NULL,
    key_id integer NOT NULL,
    step integer NOT NULL,
    value double precision NOT NULL
);


--
-- Name: rollouts; Type: TABLE; Schema: public; Owner: -
--

CREATE TABLE public.rollouts (
    id integer NOT NULL,
    run_id integer NOT NULL,
    checkpoint character varying(32) NOT NULL,
    checkpoint_step integer NOT NULL,
    checkpoint_path text NOT NULL,
    seed integer NOT NULL,
    max_steps integer NOT NULL,
    status character varying(16) NOT NULL,
    error text,
    created_at timestamp without time zone NOT NULL,
    ready_at timestamp without time zone,
    num_steps integer,
    episode_return double precision,
    data_dir text
);


--
-- Name: rollouts_id_seq; Type: SEQUENCE; Schema: public; Owner: -
--

CREATE SEQUENCE public.rollouts_id_seq
    AS integer
    START WITH 1
    INCREMENT BY 1
    NO MINVALUE
    NO MAXVALUE
    CACHE 1;


--
-- Name: rollouts_id_seq; Type: SEQUENCE OWNED BY; Schema: public; Owner: -
--

ALTER SEQUENCE public.rollouts_id_seq OWNED BY public.rollouts.id;


--
-- Name: run_events; Type: TABLE; Schema: public; Owner: -
--

CREATE TABLE public.run_events (
    id integer NOT NULL,
    run_id integer NOT NULL,
    kind character varying(16) NOT NULL,
    payload json NOT NULL,
    created_at timestamp without time zone NOT NULL
);


--
-- Name: run_events_id_seq; Type: SEQUENCE; Schema: public; Owner: -
--

CREATE SEQUENCE public.run_events_id_seq
    AS integer
    START WITH 1
    INCREMENT BY 1
    NO MINVALUE
    NO MAXVALUE
    CACHE 1;


--
-- Name: run_events_id_seq; Type: SEQUENCE OWNED BY; Schema: public; Owner: -
--

ALTER SEQUENCE public.run_events_id_seq OWNED BY public.run_events.id;


--
-- Name: run_tags; Type: TABLE; Schema: public; Owner: -
--

CREATE TABLE public.run_tags (
    run_id integer NOT NULL,
    tag character varying(64) NOT NULL,
    "position" integer NOT NULL
);


--
-- Name: runs; Type: TABLE; Schema: public; Owner: -
--

CREATE TABLE public.runs (
    id integer NOT NULL,
    status character varying(16) NOT NULL,
    source character varying(8) NOT NULL,
    env character varying(128) NOT NULL,
    method character varying(64) NOT NULL,
    helpers json NOT NULL,
    total_steps integer NOT NULL,
    seed integer NOT NULL,
    delay integer NOT NULL,
    config json NOT NULL,
    notes text NOT NULL,
    created_at timestamp without time zone NOT NULL,
    started_at timestamp without time zone,
    finished_at timestamp without time zone,
    heartbeat_at timestamp without time zone,
    iteration integer NOT NULL,
    env_steps integer NOT NULL,
    error text,
    summary json NOT NULL,
    cancel_requested boolean NOT NULL,
    worker_pid integer,
    worker_host character varying(255),
    runner_pid integer,
    run_dir text,
    owns_run_dir boolean NOT NULL
);


--
-- Name: runs_id_seq; Type: SEQUENCE; Schema: public; Owner: -
--

CREATE SEQUENCE public.runs_id_seq
    AS integer
    START WITH 1
    INCREMENT BY 1
    NO MINVALUE
    NO MAXVALUE
    CACHE 1;


--
-- Name: runs_id_seq; Type: SEQUENCE OWNED BY; Schema: public; Owner: -
--

ALTER SEQUENCE public.runs_id_seq OWNED BY public.runs.id;


--
-- Name: schema_info; Type: TABLE; Schema: public; Owner: -
--

CREATE TABLE public.schema_info (
    id integer NOT NULL,
    version integer NOT NULL
);


--
-- Name: schema_info_id_seq; Type: SEQUENCE; Schema: public; Owner: -
--

CREATE SEQUENCE public.schema_info_id_seq
    AS integer
    START WITH 1
    INCREMENT BY 1
    NO MINVALUE
    NO MAXVALUE
    CACHE 1;


--
-- Name: schema_info_id_seq; Type: SEQUENCE OWNED BY; Schema: public; Owner: -
--

ALTER SEQUENCE public.schema_info_id_seq OWNED BY public.schema_info.id;


--
-- Name: checkpoints id; Type: DEFAULT; Schema: public; Owner: -
--

ALTER TABLE ONLY public.checkpoints ALTER COLUMN id SET DEFAULT nextval('public.checkpoints_id_seq'::regclass);


--
-- Name: metric_keys id; Type: DEFAULT; Schema: public; Owner: -
--

ALTER TABLE ONLY public.metric_keys ALTER COLUMN id SET DEFAULT nextval('public.metric_keys_id_seq'::regclass);


--
-- Name: rollouts id; Type: DEFAULT; Schema: public; Owner: -
--

ALTER TABLE ONLY public.rollouts ALTER COLUMN id SET DEFAULT nextval('public.rollouts_id_seq'::regclass);


--
-- Name: run_events id; Type: DEFAULT; Schema: public; Owner: -
--

ALTER TABLE ONLY public.run_events ALTER COLUMN id SET DEFAULT nextval('public.run_events_id_seq'::regclass);


--
-- Name: runs id; Type: DEFAULT; Schema: public; Owner: -
--

ALTER TABLE ONLY public.runs ALTER COLUMN id SET DEFAULT nextval('public.runs_id_seq'::regclass);


--
-- Name: schema_info id; Type: DEFAULT; Schema: public; Owner: -
--

ALTER TABLE ONLY public.schema_info ALTER COLUMN id SET DEFAULT nextval('public.schema_info_id_seq'::regclass);


--
-- Data for Name: checkpoints; Type: TABLE DATA; Schema: public; Owner: -
--

INSERT INTO public.checkpoints VALUES (1, 1, 512, '/tmp/legacy_out2/checkpoints/step_000000512.pt', '2026-12-14 19:56:04.764657');


--
-- Data for Name: episode_points; Type: TABLE DATA; Schema: public; Owner: -
--

INSERT INTO public.episode_points VALUES (1, 1, 13, 13, 13);
INSERT INTO public.episode_points VALUES (1, 2, 27, 14, 14);
INSERT INTO public.episode_points VALUES (1, 3, 47, 20, 20);
INSERT INTO public.episode_points VALUES (1, 4, 61, 14, 14);
INSERT INTO public.episode_points VALUES (1, 5, 73, 12, 12);
INSERT INTO public.episode_points VALUES (1, 6, 88, 15, 15);
INSERT INTO public.episode_points VALUES (1, 7, 105, 17, 17);
INSERT INTO public.episode_points VALUES (1, 8, 147, 42, 42);
INSERT INTO public.episode_points VALUES (1, 9, 204, 57, 57);
INSERT INTO public.episode_points VALUES (1, 10, 222, 18, 18);
INSERT INTO public.episode_points VALUES (1, 11, 258, 36, 36);
INSERT INTO public.episode_points VALUES (1, 12, 301, 43, 43);
INSERT INTO public.episode_points VALUES (1, 13, 346, 45, 45);
INSERT INTO public.episode_points VALUES (1, 14, 445, 99, 99);
INSERT INTO public.episode_points VALUES (1, 15, 505, 60, 60);


--
-- Data for Name: metric_keys; Type: TABLE DATA; Schema: public; Owner: -
--

INSERT INTO public.metric_keys VALUES (1, 'train/policy_loss');
INSERT INTO public.metric_keys VALUES (2, 'train/value_loss');
INSERT INTO public.metric_keys VALUES (3, 'train/entropy');
INSERT INTO public.metric_keys VALUES (4, 'train/approx_kl');
INSERT INTO public.metric_keys VALUES (5, 'train/clip_fraction');
INSERT INTO public.metric_keys VALUES (6, 'train/explained_variance');
INSERT INTO public.metric_keys VALUES (7, 'shaping/helper_reward_mean/upright');
INSERT INTO public.metric_keys VALUES (8, 'shaping/helper_nonfinite/upright');
INSERT INTO public.metric_keys VALUES (9, 'shaping/helper_clipped/upright');
INSERT INTO public.metric_keys VALUES (10, 'shaping/learned_gamma');
INSERT INTO public.metric_keys VALUES (11, 'shaping/helper_weight_mean/upright');
INSERT INTO public.metric_keys VALUES (12, 'shaping/helper_weight_p10/upright');
INSERT INTO public.metric_keys VALUES (13, 'shaping/helper_weight_p90/upright');
INSERT INTO public.metric_keys VALUES (14, 'shaping/helper_weight_flipped_fraction/upright');
INSERT INTO public.metric_keys VALUES (15, 'shaping/implicit_grad_norm');
INSERT INTO public.metric_keys VALUES (16, 'shaping/solver_iterations');
INSERT INTO public.metric_keys VALUES (17, 'shaping/negative_curvature');
INSERT INTO public.metric_keys VALUES (18, 'shaping/meta_gradient_cosine');
INSERT INTO public.metric_keys VALUES (19, 'shaping/regulariser');
INSERT INTO public.metric_keys VALUES (20, 'shaping/solver_residual');
INSERT INTO public.metric_keys VALUES (21, 'train/learning_rate');
INSERT INTO public.metric_keys VALUES (22, 'train/reward_scale');
INSERT INTO public.metric_keys VALUES (23, 'rollout/primary_reward_mean');
INSERT INTO public.metric_keys VALUES (24, 'rollout/training_reward_mean');
INSERT INTO public.metric_keys VALUES (25, 'rollout/episodes');
INSERT INTO public.metric_keys VALUES (26, 'time/steps_per_second');
INSERT INTO public.metric_keys VALUES (27, 'time/elapsed_seconds');
INSERT INTO public.metric_keys VALUES (28, 'rollout/episode_return');
INSERT INTO public.metric_keys VALUES (29, 'rollout/episode_length');
INSERT INTO public.metric_keys VALUES (30, 'rollout/shaped_return');


--
-- Data for Name: metric_points; Type: TABLE DATA; Schema: public; Owner: -
--

INSERT INTO public.metric_points VALUES (1, 1, 128, -0.02048308029770851);
INSERT INTO public.metric_points VALUES (1, 2, 128, 0.9769393801689148);
INSERT INTO public.metric_points VALUES (1, 3, 128, 0.6833834052085876);
INSERT INTO public.metric_points VALUES (1, 4, 128, 0.010122604668140411);
INSERT INTO public.metric_points VALUES (1, 5, 128, 0.1484375);
INSERT INTO public.metric_points VALUES (1, 6, 128, -0.528104305267334);
INSERT INTO public.metric_points VALUES (1, 7, 128, 0.9300669974263656);
INSERT INTO public.metric_points VALUES (1, 8, 128, 0);
INSERT INTO public.metric_points VALUES (1, 9, 128, 0);
INSERT INTO public.metric_points VALUES (1, 10, 128, 0.9900000095367432);
INSERT INTO public.metric_points VALUES (1, 11, 128, 1);
INSERT INTO public.metric_points VALUES (1, 12, 128, 1);
INSERT INTO public.metric_points VALUES (1, 13, 128, 1);
INSERT INTO public.metric_points VALUES (1, 14, 128, 0);
INSERT INTO public.metric_points VALUES (1, 15, 128, 0.23193126916885376);
INSERT INTO public.metric_points VALUES (1, 16, 128, 10);
INSERT INTO public.metric_points VALUES (1, 17, 128, 0);
INSERT INTO public.metric_points VALUES (1, 18, 128, 0.5339933583437633);
INSERT INTO public.metric_points VALUES (1, 19, 128, 0);
INSERT INTO public.metric_points VALUES (1, 20, 128, 4.4668357537024796e-08);
INSERT INTO public.metric_points VALUES (1, 21, 128, 0.0003);
INSERT INTO public.metric_points VALUES (1, 22, 128, 0.1067346966481803);
INSERT INTO public.metric_points VALUES (1, 23, 128, 1);
INSERT INTO public.metric_points VALUES (1, 24, 128, 1.9300670009106398);
INSERT INTO public.metric_points VALUES (1, 25, 128, 7);
INSERT INTO public.metric_points VALUES (1, 26, 128, 249.22929054641978);
INSERT INTO public.metric_points VALUES (1, 27, 128, 0.5135832939995453);
INSERT INTO public.metric_points VALUES (1, 28, 128, 15);
INSERT INTO public.metric_points VALUES (1, 29, 128, 15);
INSERT INTO public.metric_points VALUES (1, 30, 128, 28.88002301965441);
INSERT INTO public.metric_points VALUES (1, 1, 256, -0.020203974097967148);
INSERT INTO public.metric_points VALUES (1, 2, 256, 0.3982700705528259);
INSERT INTO public.metric_points VALUES (1, 3, 256, 0.6653986573219299);
INSERT INTO public.metric_points VALUES (1, 4, 256, 0.008665578439831734);
INSERT INTO public.metric_points VALUES (1, 5, 256, 0.078125);
INSERT INTO public.metric_points VALUES (1, 6, 256, -0.8411728143692017);
INSERT INTO public.metric_points VALUES (1, 7, 256, 0.9233877734181988);
INSERT INTO public.metric_points VALUES (1, 8, 256, 0);
INSERT INTO public.metric_points VALUES (1, 9, 256, 0);
INSERT INTO public.metric_points VALUES (1, 10, 256, 0.9900000095367432);
INSERT INTO public.metric_points VALUES (1, 11, 256, 1.0014996714890003);
INSERT INTO public.metric_points VALUES (1, 12, 256, 0.9443440556526184);
INSERT INTO public.metric_points VALUES (1, 13, 256, 1.0392289638519288);
INSERT INTO public.metric_points VALUES (1, 14, 256, 0);
INSERT INTO public.metric_points VALUES (1, 15, 256, 0.39767736196517944);
INSERT INTO public.metric_points VALUES (1, 16, 256, 10);
INSERT INTO public.metric_points VALUES (1, 17, 256, 0);
INSERT INTO public.metric_points VALUES (1, 18, 256, 0.9042409525617701);
INSERT INTO public.metric_points VALUES (1, 19, 256, 0);
INSERT INTO public.metric_points VALUES (1, 20, 256, 9.039287518486849e-07);
INSERT INTO public.metric_points VALUES (1, 21, 256, 0.000225);
INSERT INTO public.metric_points VALUES (1, 22, 256, 0.04866853353700054);
INSERT INTO public.metric_points VALUES (1, 23, 256, 1);
INSERT INTO public.metric_points VALUES (1, 24, 256, 1.9251990001648664);
INSERT INTO public.metric_points VALUES (1, 25, 256, 3);
INSERT INTO public.metric_points VALUES (1, 26, 256, 260.82225875759);
INSERT INTO public.metric_points VALUES (1, 27, 256, 0.9815113219992782);
INSERT INTO public.metric_points VALUES (1, 28, 256, 39);
INSERT INTO public.metric_points VALUES (1, 29, 256, 39);
INSERT INTO public.metric_points VALUES (1, 30, 256, 74.96653393904369);
INSERT INTO public.metric_points VALUES (1, 1, 384, -0.006931156385689974);
INSERT INTO public.metric_points VALUES (1, 2, 384, 0.28709545731544495);
INSERT INTO public.metric_points VALUES (1, 3, 384, 0.6549369692802429);
INSERT INTO public.metric_points VALUES (1, 4, 384, 0.004046459216624498);
INSERT INTO public.metric_points VALUES (1, 5, 384, 0.0234375);
INSERT INTO public.metric_points VALUES (1, 6, 384, 0.13808143138885498);
INSERT INTO public.metric_points VALUES (1, 7, 384, 0.9411065537533432);
INSERT INTO public.metric_points VALUES (1, 8, 384, 0);
INSERT INTO public.metric_points VALUES (1, 9, 384, 0);
INSERT INTO public.metric_points VALUES (1, 10, 384, 0.9900000095367432);
INSERT INTO public.metric_points VALUES (1, 11, 384, 1.0221923585049808);
INSERT INTO public.metric_points VALUES (1, 12, 384, 0.9497941613197327);
INSERT INTO public.metric_points VALUES (1, 13, 384, 1.088027822971344);
INSERT INTO public.metric_points VALUES (1, 14, 384, 0);
INSERT INTO public.metric_points VALUES (1, 15, 384, 0.6047011613845825);
INSERT INTO public.metric_points VALUES (1, 16, 384, 10);
INSERT INTO public.metric_points VALUES (1, 17, 384, 0);
INSERT INTO public.metric_points VALUES (1, 18, 384, 0.9233920405386047);
INSERT INTO public.metric_points VALUES (1, 19, 384, 0);
INSERT INTO public.metric_points VALUES (1, 20, 384, 4.341923358518013e-08);
INSERT INTO public.metric_points VALUES (1, 21, 384, 0.00015);
INSERT INTO public.metric_points VALUES (1, 22, 384, 0.04822222869281354);
INSERT INTO public.metric_points VALUES (1, 23, 384, 1);
INSERT INTO public.metric_points VALUES (1, 24, 384, 1.9625814892351627);
INSERT INTO public.metric_points VALUES (1, 25, 384, 3);
INSERT INTO public.metric_points VALUES (1, 26, 384, 268.4846416184086);
INSERT INTO public.metric_points VALUES (1, 27, 384, 1.4302494089988613);
INSERT INTO public.metric_points VALUES (1, 28, 384, 41.333333333333336);
INSERT INTO public.metric_points VALUES (1, 29, 384, 41.333333333333336);
INSERT INTO public.metric_points VALUES (1, 30, 384, 80.58563319842021);
INSERT INTO public.metric_points VALUES (1, 1, 512, -0.0025290902704000473);
INSERT INTO public.metric_points VALUES (1, 2, 512, 0.12548130750656128);
INSERT INTO public.metric_points VALUES (1, 3, 512, 0.6675395965576172);
INSERT INTO public.metric_points VALUES (1, 4, 512, 0.0003290330059826374);
INSERT INTO public.metric_points VALUES (1, 5, 512, 0);
INSERT INTO public.metric_points VALUES (1, 6, 512, -0.05274176597595215);
INSERT INTO public.metric_points VALUES (1, 7, 512, 0.9302184027417297);
INSERT INTO public.metric_points VALUES (1, 8, 512, 0);
INSERT INTO public.metric_points VALUES (1, 9, 512, 0);
INSERT INTO public.metric_points VALUES (1, 10, 512, 0.9900000095367432);
INSERT INTO public.metric_points VALUES (1, 11, 512, 1.1089660804718733);
INSERT INTO public.metric_points VALUES (1, 12, 512, 1.0022839188575745);
INSERT INTO public.metric_points VALUES (1, 13, 512, 1.2562677145004273);
INSERT INTO public.metric_points VALUES (1, 14, 512, 0);
INSERT INTO public.metric_points VALUES (1, 15, 512, 0.3854917883872986);
INSERT INTO public.metric_points VALUES (1, 16, 512, 10);
INSERT INTO public.metric_points VALUES (1, 17, 512, 0);
INSERT INTO public.metric_points VALUES (1, 18, 512, 0.9895441377354167);
INSERT INTO public.metric_points VALUES (1, 19, 512, 0);
INSERT INTO public.metric_points VALUES (1, 20, 512, 6.422704378583523e-07);
INSERT INTO public.metric_points VALUES (1, 21, 512, 7.5e-05);
INSERT INTO public.metric_points VALUES (1, 22, 512, 0.03252850774088326);
INSERT INTO public.metric_points VALUES (1, 23, 512, 1);
INSERT INTO public.metric_points VALUES (1, 24, 512, 2.0305871460586786);
INSERT INTO public.metric_points VALUES (1, 25, 512, 2);
INSERT INTO public.metric_points VALUES (1, 26, 512, 273.7266827214867);
INSERT INTO public.metric_points VALUES (1, 27, 512, 1.8704789570001594);
INSERT INTO public.metric_points VALUES (1, 28, 512, 79.5);
INSERT INTO public.metric_points VALUES (1, 29, 512, 79.5);
INSERT INTO public.metric_points VALUES (1, 30, 512, 160.6690173149109);


--
-- Data for Name: rollouts; Type: TABLE DATA; Schema: public; Owner: -
--



--
-- Data for Name: run_events; Type: TABLE DATA; Schema: public; Owner: -
--

INSERT INTO public.run_events VALUES (1, 1, 'status', '{"run_id": 1, "status": "running", "error": null, "env_steps": 0}', '2026-12-14 19:56:01.897815');
INSERT INTO public.run_events VALUES (2, 1, 'metrics', '{"run_id": 1, "iteration": 1, "env_steps": 128, "values": {"train/policy_loss": -0.02048308029770851, "train/value_loss": 0.9769393801689148, "train/entropy": 0.6833834052085876, "train/approx_kl": 0.010122604668140411, "train/clip_fraction": 0.1484375, "train/explained_variance": -0.528104305267334, "shaping/helper_reward_mean/upright": 0.9300669974263656, "shaping/helper_nonfinite/upright": 0.0, "shaping/helper_clipped/upright": 0.0, "shaping/learned_gamma": 0.9900000095367432, "shaping/helper_weight_mean/upright": 1.0, "shaping/helper_weight_p10/upright": 1.0, "shaping/helper_weight_p90/upright": 1.0, "shaping/helper_weight_flipped_fraction/upright": 0.0, "shaping/implicit_grad_norm": 0.23193126916885376, "shaping/solver_iterations": 10.0, "shaping/negative_curvature": 0.0, "shaping/meta_gradient_cosine": 0.5339933583437633, "shaping/regulariser": 0.0, "shaping/solver_residual": 4.4668357537024796e-08, "train/learning_rate": 0.0003, "train/reward_scale": 0.1067346966481803, "rollout/primary_reward_mean": 1.0, "rollout/training_reward_mean": 1.9300670009106398, "rollout/episodes": 7.0, "time/steps_per_second": 249.22929054641978, "time/elapsed_seconds": 0.5135832939995453, "rollout/episode_return": 15.0, "rollout/episode_length": 15.0, "rollout/shaped_return": 28.88002301965441}, "episodes": [{"env_steps": 13, "return": 13.0, "length": 13}, {"env_steps": 27, "return": 14.0, "length": 14}, {"env_steps": 47, "return": 20.0, "length": 20}, {"env_steps": 61, "return": 14.0, "length": 14}, {"env_steps": 73, "return": 12.0, "length": 12}, {"env_steps": 88, "return": 15.0, "length": 15}, {"env_steps": 105, "return": 17.0, "length": 17}]}', '2026-12-14 19:56:03.412435');
INSERT INTO public.run_events VALUES (3, 1, 'metrics', '{"run_id": 1, "iteration": 2, "env_steps": 256, "values": {"train/policy_loss": -0.020203974097967148, "train/value_loss": 0.3982700705528259, "train/entropy": 0.6653986573219299, "train/approx_kl": 0.008665578439831734, "train/clip_fraction": 0.078125, "train/explained_variance": -0.8411728143692017, "shaping/helper_reward_mean/upright": 0.9233877734181988, "shaping/helper_nonfinite/upright": 0.0, "shaping/helper_clipped/upright": 0.0, "shaping/learned_gamma": 0.9900000095367432, "shaping/helper_weight_mean/upright": 1.0014996714890003, "shaping/helper_weight_p10/upright": 0.9443440556526184, "shaping/helper_weight_p90/upright": 1.0392289638519288, "shaping/helper_weight_flipped_fraction/upright": 0.0, "shaping/implicit_grad_norm": 0.39767736196517944, "shaping/solver_iterations": 10.0, "shaping/negative_curvature": 0.0, "shaping/meta_gradient_cosine": 0.9042409525617701, "shaping/regulariser": 0.0, "shaping/solver_residual": 9.039287518486849e-07, "train/learning_rate": 0.000225, "train/reward_scale": 0.04866853353700054, "rollout/primary_reward_mean": 1.0, "rollout/training_reward_mean": 1.9251990001648664, "rollout/episodes": 3.0, "time/steps_per_second": 260.82225875759, "time/elapsed_seconds": 0.9815113219992782, "rollout/episode_return": 39.0, "rollout/episode_length": 39.0, "rollout/shaped_return": 74.96653393904369}, "episodes": [{"env_steps": 147, "return": 42.0, "length": 42}, {"env_steps": 204, "return": 57.0, "length": 57}, {"env_steps": 222, "return": 18.0, "length": 18}]}', '2026-12-14 19:56:03.868727');
INSERT INTO public.run_events VALUES (4, 1, 'metrics', '{"run_id": 1, "iteration": 3, "env_steps": 384, "values": {"train/policy_loss": -0.006931156385689974, "train/value_loss": 0.28709545731544495, "train/entropy": 0.6549369692802429, "train/approx_kl": 0.004046459216624498, "train/clip_fraction": 0.0234375, "train/explained_variance": 0.13808143138885498, "shaping/helper_reward_mean/upright": 0.9411065537533432, "shaping/helper_nonfinite/upright": 0.0, "shaping/helper_clipped/upright": 0.0, "shaping/learned_gamma": 0.9900000095367432, "shaping/helper_weight_mean/upright": 1.0221923585049808, "shaping/helper_weight_p10/upright": 0.9497941613197327, "shaping/helper_weight_p90/upright": 1.088027822971344, "shaping/helper_weight_flipped_fraction/upright": 0.0, "shaping/implicit_grad_norm": 0.6047011613845825, "shaping/solver_iterations": 10.0, "shaping/negative_curvature": 0.0, "shaping/meta_gradient_cosine": 0.9233920405386047, "shaping/regulariser": 0.0, "shaping/solver_residual": 4.341923358518013e-08, "train/learning_rate": 0.00015, "train/reward_scale": 0.04822222869281354, "rollout/primary_reward_mean": 1.0, "rollout/training_reward_mean": 1.9625814892351627, "rollout/episodes": 3.0, "time/steps_per_second": 268.4846416184086, "time/elapsed_seconds": 1.4302494089988613, "rollout/episode_return": 41.333333333333336, "rollout/episode_length": 41.333333333333336, "rollout/shaped_return": 80.58563319842021}, "episodes": [{"env_steps": 258, "return": 36.0, "length": 36}, {"env_steps": 301, "return": 43.0, "length": 43}, {"env_steps": 346, "return": 45.0, "length": 45}]}', '2026-12-14 19:56:04.317837');
INSERT INTO public.run_events VALUES (5, 1, 'metrics', '{"run_id": 1, "iteration": 4, "env_steps": 512, "values": {"train/policy_loss": -0.0025290902704000473, "train/value_loss": 0.12548130750656128, "train/entropy": 0.6675395965576172, "train/approx_kl": 0.0003290330059826374, "train/clip_fraction": 0.0, "train/explained_variance": -0.05274176597595215, "shaping/helper_reward_mean/upright": 0.9302184027417297, "shaping/helper_nonfinite/upright": 0.0, "shaping/helper_clipped/upright": 0.0, "shaping/learned_gamma": 0.9900000095367432, "shaping/helper_weight_mean/upright": 1.1089660804718733, "shaping/helper_weight_p10/upright": 1.0022839188575745, "shaping/helper_weight_p90/upright": 1.2562677145004273, "shaping/helper_weight_flipped_fraction/upright": 0.0, "shaping/implicit_grad_norm": 0.3854917883872986, "shaping/solver_iterations": 10.0, "shaping/negative_curvature": 0.0, "shaping/meta_gradient_cosine": 0.9895441377354167, "shaping/regulariser": 0.0, "shaping/solver_residual": 6.422704378583523e-07, "train/learning_rate": 7.5e-05, "train/reward_scale": 0.03252850774088326, "rollout/primary_reward_mean": 1.0, "rollout/training_reward_mean": 2.0305871460586786, "rollout/episodes": 2.0, "time/steps_per_second": 273.7266827214867, "time/elapsed_seconds": 1.8704789570001594, "rollout/episode_return": 79.5, "rollout/episode_length": 79.5, "rollout/shaped_return": 160.6690173149109}, "episodes": [{"env_steps": 445, "return": 99.0, "length": 99}, {"env_steps": 505, "return": 60.0, "length": 60}]}', '2026-12-14 19:56:04.757859');
INSERT INTO public.run_events VALUES (6, 1, 'checkpoint', '{"run_id": 1, "env_steps": 512, "path": "/tmp/legacy_out2/checkpoints/step_000000512.pt"}', '2026-12-14 19:56:04.763359');
INSERT INTO public.run_events VALUES (7, 1, 'status', '{"run_id": 1, "status": "finished", "error": null, "env_steps": 512}', '2026-12-14 19:56:04.775205');
INSERT INTO public.run_events VALUES (8, 2, 'status', '{"run_id": 2, "status": "queued", "error": null, "env_steps": 0}', '2026-12-14 19:56:12.413748');
INSERT INTO public.run_events VALUES (9, 1, 'updated', '{"run_id": 1, "tags": ["legacy", "demo"], "notes": "made before migrations"}', '2026-12-14 19:56:12.423639');


--
-- Data for Name: run_tags; Type: TABLE DATA; Schema: public; Owner: -
--

INSERT INTO public.run_tags VALUES (2, 'legacy', 0);
INSERT INTO public.run_tags VALUES (2, 'queued-one', 1);
INSERT INTO public.run_tags VALUES (1, 'legacy', 0);
INSERT INTO public.run_tags VALUES (1, 'demo', 1);


--
-- Data for Name: runs; Type: TABLE DATA; Schema: public; Owner: -
--

INSERT INTO public.runs VALUES (2, 'queued', 'api', 'CartPole-v1', 'ppo', '[]', 1000, 7, 0, '{"learning_rate": 0.001}', 'queued before the upgrade', '2026-12-14 19:56:12.39134', NULL, NULL, NULL, 0, 0, NULL, '{}', false, NULL, NULL, NULL, NULL, false);
INSERT INTO public.runs VALUES (1, 'finished', 'cli', 'CartPole-v1', 'implicit', '[{"name": "upright", "expression": "1-abs(theta)"}]', 512, 3, 0, '{"num_steps": 128}', 'made before migrations', '2026-12-14 19:56:01.891928', '2026-12-14 19:56:01.891928', '2026-12-14 19:56:04.772725', '2026-12-14 19:56:04.757046', 4, 512, NULL, '{"episodes": 15, "latest_return": 79.5, "steps_per_second": 271.7085418813393, "elapsed_seconds": 1.8843721159992128, "helper_nonfinite": {"upright": 0}, "final_return": 33.666666666666664}', false, NULL, 'vm', NULL, '/tmp/legacy_out2', false);


--
-- Data for Name: schema_info; Type: TABLE DATA; Schema: public; Owner: -
--

INSERT INTO public.schema_info VALUES (1, 1);


--
-- Name: checkpoints_id_seq; Type: SEQUENCE SET; Schema: public; Owner: -
--

SELECT pg_catalog.setval('public.checkpoints_id_seq', 1, true);


--
-- Name: metric_keys_id_seq; Type: SEQUENCE SET; Schema: public; Owner: -
--

SELECT pg_catalog.setval('public.metric_keys_id_seq', 30, true);


--
-- Name: rollouts_id_seq; Type: SEQUENCE SET; Schema: public; Owner: -
--

SELECT pg_catalog.setval('public.rollouts_id_seq', 1, false);


--
-- Name: run_events_id_seq; Type: SEQUENCE SET; Schema: public; Owner: -
--

SELECT pg_catalog.setval('public.run_events_id_seq', 9, true);


--
-- Name: runs_id_seq; Type: SEQUENCE SET; Schema: public; Owner: -
--

SELECT pg_catalog.setval('public.runs_id_seq', 2, true);


--
-- Name: schema_info_id_seq; Type: SEQUENCE SET; Schema: public; Owner: -
--

SELECT pg_catalog.setval('public.schema_info_id_seq', 1, false);


--
-- Name: checkpoints checkpoints_pkey; Type: CONSTRAINT; Schema: public; Owner: -
--

ALTER TABLE ONLY public.checkpoints
    ADD CONSTRAINT checkpoints_pkey PRIMARY KEY (id);


--
-- Name: episode_points episode_points_pkey; Type: CONSTRAINT; Schema: public; Owner: -
--

ALTER TABLE ONLY public.episode_points
    ADD CONSTRAINT episode_points_pkey PRIMARY KEY (run_id, number);


--
-- Name: metric_keys metric_keys_name_key; Type: CONSTRAINT; Schema: public; Owner: -
--

ALTER TABLE ONLY public.metric_keys
    ADD CONSTRAINT metric_keys_name_key UNIQUE (name);


--
-- Name: metric_keys metric_keys_pkey; Type: CONSTRAINT; Schema: public; Owner: -
--

ALTER TABLE ONLY public.metric_keys
    ADD CONSTRAINT metric_keys_pkey PRIMARY KEY (id);


--
-- Name: metric_points metric_points_pkey; Type: CONSTRAINT; Schema: public; Owner: -
--

ALTER TABLE ONLY public.metric_points
    ADD CONSTRAINT metric_points_pkey PRIMARY KEY (run_id, key_id, step);


--
-- Name: rollouts rollouts_pkey; Type: CONSTRAINT; Schema: public; Owner: -
--

ALTER TABLE ONLY public.rollouts
    ADD CONSTRAINT rollouts_pkey PRIMARY KEY (id);


--
-- Name: run_events run_events_pkey; Type: CONSTRAINT; Schema: public; Owner: -
--

ALTER TABLE ONLY public.run_events
    ADD CONSTRAINT run_events_pkey PRIMARY KEY (id);


--
-- Name: run_tags run_tags_pkey; Type: CONSTRAINT; Schema: public; Owner: -
--

ALTER TABLE ONLY public.run_tags
    ADD CONSTRAINT run_tags_pkey PRIMARY KEY (run_id, tag);


--
-- Name: runs runs_pkey; Type: CONSTRAINT; Schema: public; Owner: -
--

ALTER TABLE ONLY public.runs
    ADD CONSTRAINT runs_pkey PRIMARY KEY (id);


--
-- Name: schema_info schema_info_pkey; Type: CONSTRAINT; Schema: public; Owner: -
--

ALTER TABLE ONLY public.schema_info
    ADD CONSTRAINT schema_info_pkey PRIMARY KEY (id);


--
-- Name: ix_checkpoints_run_id; Type: INDEX; Schema: public; Owner: -
--

CREATE INDEX ix_checkpoints_run_id ON public.checkpoints USING btree (run_id);


--
-- Name: ix_episode_points_run_step; Type: INDEX; Schema: public; Owner: -
--

CREATE INDEX ix_episode_points_run_step ON public.episode_points USING btree (run_id, env_steps);


--
-- Name: ix_rollouts_run_id; Type: INDEX; Schema: public; Owner: -
--

CREATE INDEX ix_rollouts_run_id ON public.rollouts USING btree (run_id);


--
-- Name: ix_run_events_run_id_id; Type: INDEX; Schema: public; Owner: -
--

CREATE INDEX ix_run_events_run_id_id ON public.run_events USING btree (run_id, id);


--
-- Name: ix_run_tags_tag; Type: INDEX; Schema: public; Owner: -
--

CREATE INDEX ix_run_tags_tag ON public.run_tags USING btree (tag);


--
-- Name: ix_runs_created_at; Type: INDEX; Schema: public; Owner: -
--

CREATE INDEX ix_runs_created_at ON public.runs USING btree (created_at);


--
-- Name: ix_runs_env; Type: INDEX; Schema: public; Owner: -
--

CREATE INDEX ix_runs_env ON public.runs USING btree (env);


--
-- Name: ix_runs_method; Type: INDEX; Schema: public; Owner: -
--

CREATE INDEX ix_runs_method ON public.runs USING btree (method);


--
-- Name: ix_runs_status; Type: INDEX; Schema: public; Owner: -
--

CREATE INDEX ix_runs_status ON public.runs USING btree (status);


--
-- Name: checkpoints checkpoints_run_id_fkey; Type: FK CONSTRAINT; Schema: public; Owner: -
--

ALTER TABLE ONLY public.checkpoints
    ADD CONSTRAINT checkpoints_run_id_fkey FOREIGN KEY (run_id) REFERENCES public.runs(id) ON DELETE CASCADE;


--
-- Name: episode_points episode_points_run_id_fkey; Type: FK CONSTRAINT; Schema: public; Owner: -
--

ALTER TABLE ONLY public.episode_points
    ADD CONSTRAINT episode_points_run_id_fkey FOREIGN KEY (run_id) REFERENCES public.runs(id) ON DELETE CASCADE;


--
-- Name: metric_points metric_points_key_id_fkey; Type: FK CONSTRAINT; Schema: public; Owner: -
--

ALTER TABLE ONLY public.metric_points
    ADD CONSTRAINT metric_points_key_id_fkey FOREIGN KEY (key_id) REFERENCES public.metric_keys(id);


--
-- Name: metric_points metric_points_run_id_fkey; Type: FK CONSTRAINT; Schema: public; Owner: -
--

ALTER TABLE ONLY public.metric_points
    ADD CONSTRAINT metric_points_run_id_fkey FOREIGN KEY (run_id) REFERENCES public.runs(id) ON DELETE CASCADE;


--
-- Name: rollouts rollouts_run_id_fkey; Type: FK CONSTRAINT; Schema: public; Owner: -
--

ALTER TABLE ONLY public.rollouts
    ADD CONSTRAINT rollouts_run_id_fkey FOREIGN KEY (run_id) REFERENCES public.runs(id) ON DELETE CASCADE;


--
-- Name: run_tags run_tags_run_id_fkey; Type: FK CONSTRAINT; Schema: public; Owner: -
--

ALTER TABLE ONLY public.run_tags
    ADD CONSTRAINT run_tags_run_id_fkey FOREIGN KEY (run_id) REFERENCES public.runs(id) ON DELETE CASCADE;


--
-- PostgreSQL database dump complete
--


