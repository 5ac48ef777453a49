# cpgrl actors: an Indexed Job; the completion index is the actor id. A failed pod is
# replaced with the same index (a new incarnation); the learner discards the old one's data.
apiVersion: batch/v1
kind: Job
metadata:
  name: cpgrl-actors
  labels: {app: cpgrl, role: actor}
spec:
  completionMode: Indexed
  completions: 4
  parallelism: 4
  backoffLimitPerIndex: 100
  template:
    metadata:
      labels: {app: cpgrl, role: actor}
    spec:
      restartPolicy: OnFailure
      # uid/gid 10001 is the image's user cpgrl.
      securityContext: {runAsNonRoot: true, runAsUser: 10001, runAsGroup: 10001}
      containers:
        - name: actor
          # The root Dockerfile builds it (docker build -t cpgrl:latest .); no registry has it.
          image: cpgrl:latest
          imagePullPolicy: IfNotPresent
          command: ["/bin/sh", "-c",
                    "exec /opt/cpgrl/bin/actor --connect tcp/cpgrl-router:7447 --run forward-cluster --id $JOB_COMPLETION_INDEX --envs 32 --threads 1 --lease-ms 3000"]
          resources:
            requests: {cpu: "1", memory: 512Mi}
